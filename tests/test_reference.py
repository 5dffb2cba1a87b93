"""The compiled kernel agrees exactly with the plain reference step, given the same draws."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from conftest import small_configs
from emoswarm.engine import make_params
from emoswarm.engine.kernel import SCRATCH, initial_state, step
from emoswarm.engine.rng import run_key
from emoswarm.heuristics import BUILTIN, STATES, Heuristic
from reference import copy_state, reference_step

heuristics = st.one_of(
    st.sampled_from(list(BUILTIN.values())),
    st.builds(
        Heuristic,
        name=st.just("drawn"),
        invite_states=st.frozensets(st.sampled_from(STATES)),
        hunger_threshold=st.sampled_from([10.0, 50.0, 90.0]),
        loneliness_threshold=st.sampled_from([10.0, 50.0, 90.0]),
        boundary=st.sampled_from(["low", "high"]),
    ),
)


def assert_same(kernel_state, ref_state, t):
    for name, a, b in zip(kernel_state._fields, kernel_state, ref_state, strict=True):
        if name in SCRATCH:  # scratch space of a step, not state
            continue
        assert np.array_equal(a, b), f"step {t}: {name} differs\nkernel {a}\nref    {b}"


@given(
    config=small_configs(), heuristic=heuristics, seed=st.integers(0, 2**32), run=st.integers(0, 99)
)
def test_kernel_matches_reference_step_by_step(config, heuristic, seed, run):
    p = make_params(config, heuristic)
    key = np.uint64(run_key(seed, run))
    s = initial_state(p, key)
    for t in range(p.steps):
        expected = reference_step(p, s, key, t)
        step(p, s, key, t)
        assert_same(s, expected, t)


def test_reference_is_exercised_on_the_paper_scenario():
    """On the paper's case A with rsii, the reference sees settling, inviting and recruits."""
    from emoswarm.config import load_scenario

    config = load_scenario("paper-a", {"steps": 400})
    p = make_params(config, BUILTIN["rsii"])
    seen = set()
    for run in range(6):
        key = np.uint64(run_key(3, run))
        s = initial_state(p, key)
        for t in range(p.steps):
            expected = reference_step(p, s, key, t)
            step(p, s, key, t)
            assert_same(s, expected, t)
            seen.update(int(v) for v in np.unique(s.behaviour))
            if s.inviting.any():
                seen.add("inviting")
        _ = copy_state(s)
    assert {0, 1, 2, "inviting"} <= seen

"""Robots with bodies (engine/bodies.py): defaults, invariants, options and limits."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.stats import ks_2samp

from emoswarm.config import ConfigError, load_scenario
from emoswarm.engine import bodies, make_params, run_batch
from emoswarm.heuristics import BUILTIN
from emoswarm.simulate import resolve

DATA = Path(__file__).parent / "data" / "point_model_tables.json"
BODY = {"robots.radius": 0.35, "robots.max_turn": 0.5, "robots.avoidance_range": 0.3}


def min_gap_share(x: np.ndarray, y: np.ndarray, radius: float) -> float:
    """The largest overlap of two bodies, as a share of a diameter (<= 0: none)."""
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    np.fill_diagonal(d, np.inf)
    return float((2 * radius - d.min()) / (2 * radius))


# --------------------------------------------------------------------------- defaults


def test_defaults_are_the_point_model_tables_from_before_the_body_model():
    """Every body option at its default: the point model's tables from before the body model.

    The tables were made with ``scripts/point_model_tables.py`` run on the kernel without the
    body model, the kernel branch's tip aad20a0 (``git worktree add --detach /tmp/k aad20a0``,
    then ``PYTHONPATH=/tmp/k/src .venv/bin/python scripts/point_model_tables.py``): runs 0-3
    and 17, seed 7, of paper-a and paper-b with rs, rsii and hl.
    """
    expected = json.loads(DATA.read_text())
    for cell, cols in expected.items():
        scenario, h = cell.split("/")
        config = load_scenario(scenario)
        assert not config.bodies_on
        r = run_batch(config, BUILTIN[h], [0, 1, 2, 3, 17], seed=7)
        for col, values in cols.items():
            assert getattr(r, col).tolist() == values, (cell, col)


def test_body_path_with_points_equals_the_point_kernel_exactly():
    """radius 0, max_turn pi, no noise through the body model's own stages: the same runs."""
    for scenario in ("paper-a", "paper-b"):
        config = load_scenario(scenario, {"steps": 600})
        for h in ("hl", "rsii"):
            a = run_batch(config, BUILTIN[h], 6, seed=11)
            b = bodies.run_batch(config, make_params(config, BUILTIN[h]), np.arange(6), 11)
            assert np.array_equal(a.prey_removed, b.prey_removed)
            assert np.array_equal(a.invite_steps, b.invite_steps)
            assert np.array_equal(a.curves, b.curves)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "key, value",
    [
        ("robots.radius", -0.1),
        ("robots.radius", float("nan")),
        ("robots.radius", float("inf")),
        ("robots.max_turn", 0.0),
        ("robots.max_turn", 4.0),
        ("robots.max_turn", float("nan")),
        ("robots.avoidance_range", -1.0),
        ("sensing.detect_probability", 1.5),
        ("sensing.detect_probability", -0.1),
        ("sensing.detect_probability", float("nan")),
        ("radio.loss_probability", 2.0),
        ("radio.loss_probability", float("nan")),
        ("radio.range_noise", -1.0),
        ("radio.range_noise", float("inf")),
        ("physics.engine", "box2d"),
    ],
)
def test_bad_body_options_name_the_key(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_scenario("paper-a", {key: value})


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"robots.radius": 25.0}, "robots.radius"),  # wider than the field
        ({"robots.radius": 8.0}, "robots.radius"),  # 30 bodies reach beyond the field
        ({"robots.radius": 0.35, "release.points": [[0, 0], [1, 1]]}, "release.points"),
        ({"robots.radius": 0.35, "release.scatter": 1.0}, "robots.radius"),
        ({"physics.engine": "chipmunk"}, "physics.engine"),  # chipmunk needs bodies
    ],
)
def test_bodies_that_cannot_be_placed_are_refused(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        resolve("paper-a", "hl", overrides)


def test_cli_refuses_unplaceable_bodies_with_status_2_and_writes_nothing(tmp_path):
    from click.testing import CliRunner

    from emoswarm.cli import main

    out = tmp_path / "out"
    res = CliRunner().invoke(
        main, ["run", "paper-a", "-n", "2", "--out", str(out), "--set", "robots.radius=8"]
    )
    assert res.exit_code == 2 and "robots.radius" in res.output
    assert not out.exists()


def test_release_is_a_packed_disc_around_each_point():
    config = load_scenario("bodies-b", {"steps": 1})
    r = run_batch(config, BUILTIN["rs"], 1, seed=0, record=1).records[0]
    x, y = r.x[0], r.y[0]
    assert min_gap_share(x, y, 0.35) <= 0  # no overlap at all at release
    pts = np.asarray(config.release_points, dtype=float)
    for k, (px, py) in enumerate(pts):
        mine = slice(15 * k, 15 * (k + 1))
        d = np.hypot(x[mine] - px, y[mine] - py)
        # 15 discs of diameter 0.7 on a hexagonal lattice: two rings around the centre one.
        assert d.min() == 0.0 and d.max() < 2 * 0.7 * 1.01


# --------------------------------------------------------------------------- invariants


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
@given(
    robots=st.integers(2, 24),
    radius=st.floats(0.05, 0.6),
    max_turn=st.floats(0.1, math.pi),
    avoid=st.sampled_from([0.0, 0.2, 1.0]),
    detect=st.sampled_from([1.0, 0.5]),
    corners=st.sampled_from([1, 2, 4]),
    exhausted=st.sampled_from(["settle", "search"]),
    seed=st.integers(0, 1000),
)
def test_bodies_never_overlap_prey_is_conserved_settled_robots_never_move(
    robots, radius, max_turn, avoid, detect, corners, exhausted, seed
):
    size = 12.0
    pts = [[0.0, 0.0], [size, size], [size, 0.0], [0.0, size]][:corners]
    over = {
        "steps": 150,
        "field.size": size,
        "robots.count": robots,
        "robots.radius": radius,
        "robots.max_turn": max_turn,
        "robots.avoidance_range": avoid,
        "robots.capacity": 20.0,
        "sensing.detect_probability": detect,
        "release.points": pts,
        "prey.patches": [{"count": 3, "content": 60.0}],
        "invite.range": 8.0,
        "graze.on_exhausted": exhausted,
    }
    try:
        config, _ = resolve("paper-a", "rsii", over)
    except ConfigError:
        assume(False)
    res = run_batch(config, BUILTIN["rsii"], 1, seed=seed, record=1)
    rec = res.records[0]
    worst = max(min_gap_share(rec.x[t], rec.y[t], radius) for t in range(rec.x.shape[0]))
    assert worst <= bodies.OVERLAP_TOLERANCE
    removed = np.concatenate([[0.0], res.curves[0]])
    assert np.allclose(rec.prey_left.sum(axis=1) + removed, config.prey_total)
    assert np.all(rec.prey_left >= 0)
    settled = (rec.behaviour[:-1] >= 2) & (rec.behaviour[1:] >= 2)
    moved = (rec.x[1:] != rec.x[:-1]) | (rec.y[1:] != rec.y[:-1])
    assert not (settled & moved).any()
    full = rec.behaviour[:-1] == 3
    assert not (full & moved).any()
    assert np.all(rec.behaviour[1:][full] == 3)  # shut down for good, and stays put


def test_heading_changes_by_at_most_the_turn_limit():
    config = load_scenario("bodies-a", {"steps": 400, "robots.max_turn": 0.3})
    rec = run_batch(config, BUILTIN["hl"], 1, seed=5, record=1).records[0]
    turn = np.abs((np.diff(rec.heading, axis=0) + np.pi) % (2 * np.pi) - np.pi)
    assert turn.max() <= 0.3 + 1e-9
    searching = rec.behaviour[1:] <= 1
    assert turn[searching].max() > 0.29  # the limit is reached, not just respected


def test_a_patch_holds_only_the_bodies_that_fit():
    """Grazers on a patch of radius 1 have their centres on it: at most 5 bodies of radius 0.5.

    (Packing discs in a disc: 6 or 7 need a ratio of radii of exactly 3, centres on the rim.)
    """
    config = load_scenario("paper-a", {"steps": 600, "robots.radius": 0.5})
    rec = run_batch(config, BUILTIN["rsii"], 1, seed=2, record=1).records[0]
    grazing = rec.behaviour == 2
    per_patch = []
    for t in range(rec.x.shape[0]):
        g = grazing[t]
        d = np.hypot(rec.x[t][g][:, None] - rec.prey_x, rec.y[t][g][:, None] - rec.prey_y)
        per_patch.append(np.bincount(d.argmin(axis=1), minlength=rec.prey_x.size).max())
    assert 2 <= max(per_patch) <= 5


# --------------------------------------------------------------------------- options


def test_lost_radio_makes_hl_and_rsii_remove_what_rs_removes():
    """loss 1: nobody hears an invite, so inviting changes nothing; in distribution and run by run."""
    config = load_scenario("bodies-a", {"radio.loss_probability": 1.0, "steps": 800})
    rs = run_batch(config, BUILTIN["rs"], 40, seed=3).prey_removed
    for h in ("hl", "rsii"):
        res = run_batch(config, BUILTIN[h], 40, seed=3)
        assert res.invite_steps.sum() > 0  # they do invite, into the void
        assert ks_2samp(res.prey_removed, rs).pvalue > 0.05
        assert np.array_equal(res.prey_removed, rs)
    # Control: with the radio on, hl removes more than rs (the KS test can tell them apart).
    heard = load_scenario("bodies-a", {"steps": 800})
    hl = run_batch(heard, BUILTIN["hl"], 40, seed=3).prey_removed
    rs_on = run_batch(heard, BUILTIN["rs"], 40, seed=3).prey_removed
    assert ks_2samp(hl, rs_on).pvalue < 0.01


def test_no_detection_removes_nothing():
    config = load_scenario("bodies-a", {"sensing.detect_probability": 0.0, "steps": 500})
    for h in ("rs", "hl"):
        res = run_batch(config, BUILTIN[h], 8, seed=1)
        assert res.prey_removed.sum() == 0 and res.invite_steps.sum() == 0


def test_detect_probability_just_below_one_misses_nothing():
    """Points with detect probability 1 - 1e-15 (almost) never miss: the point model's runs exactly."""
    config = load_scenario("paper-a", {"steps": 500})
    almost = config.replace({"sensing.detect_probability": 1 - 1e-15})
    a = run_batch(config, BUILTIN["hl"], 5, seed=4)
    b = run_batch(almost, BUILTIN["hl"], 5, seed=4)
    assert np.array_equal(a.prey_removed, b.prey_removed)


def test_range_noise_changes_who_is_heard_but_not_the_point_model_streams():
    config = load_scenario("paper-a", {"steps": 500})
    noisy = config.replace({"radio.range_noise": 3.0})
    a = run_batch(config, BUILTIN["rsii"], 20, seed=4)
    b = run_batch(noisy, BUILTIN["rsii"], 20, seed=4)
    rs = run_batch(config, BUILTIN["rs"], 20, seed=4)
    assert not np.array_equal(a.prey_removed, b.prey_removed)
    assert b.prey_removed.mean() > rs.prey_removed.mean()  # invites still recruit


def test_radius_to_zero_converges_to_the_point_model():
    """radius -> 0 with turn limit pi and no noise: removal tends to the point model's (KS)."""
    base = load_scenario("paper-a", {"steps": 1000})
    point = run_batch(base, BUILTIN["hl"], 100, seed=8).prey_removed
    tiny = run_batch(base.replace({"robots.radius": 1e-3}), BUILTIN["hl"], 100, seed=8)
    assert ks_2samp(tiny.prey_removed, point).pvalue > 0.05
    # Control: e-puck bodies with a turn limit are told apart by the same test.
    big = run_batch(base.replace(BODY), BUILTIN["hl"], 100, seed=8).prey_removed
    assert ks_2samp(big, point).pvalue < 0.01


def test_runs_do_not_depend_on_the_batch():
    config = load_scenario("bodies-b", {"steps": 300})
    all_ = run_batch(config, BUILTIN["hl"], 6, seed=9)
    one = run_batch(config, BUILTIN["hl"], [4], seed=9)
    assert all_.prey_removed[4] == one.prey_removed[0]
    assert np.array_equal(all_.curves[4], one.curves[0])


def test_runs_do_not_depend_on_the_body_grid():
    """Ties between bodies go to the lowest index, so the cell size never changes a run."""
    config = load_scenario("bodies-a", {"steps": 300})
    p, bp = bodies.make_body_params(config, make_params(config, BUILTIN["hl"]))
    out = []
    for cells in (bp.cells, 4, 1024):
        curves = np.zeros((4, 300))
        out.append(bodies.simulate_runs(p, bp._replace(cells=cells), 3, np.arange(4), curves))
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])


def test_reproduce_takes_two_scenarios_and_body_studies_sweep_body_readings(tmp_path):
    from click.testing import CliRunner

    from emoswarm.cli import main
    from emoswarm.study.experiment import BODY_READINGS, READINGS, Study, readings_for

    out = tmp_path / "study"
    res = CliRunner().invoke(main, ["reproduce", "--scenarios", "bodies-a", "--out", str(out)])
    assert res.exit_code == 2 and "--scenarios" in res.output and not out.exists()
    assert readings_for(Study()) == READINGS
    body = readings_for(Study(scenarios=("bodies-a", "bodies-b")))
    assert {r.name for r in BODY_READINGS} <= {r.name for r in body}
    assert "release-scatter-2" not in {r.name for r in body}  # 30 bodies do not fit in r = 2
    for r in body:  # every reading of a body study can be placed and run
        for s in ("bodies-a", "bodies-b"):
            resolve(s, "hl", dict(r.overrides))


def test_a_body_study_with_sensitivity_passes_the_checks_before_it_runs(tmp_path):
    """The checks made before anything runs use the body study's readings (they used the point
    model's, so `reproduce --scenarios bodies-a,bodies-b --sensitivity` exited 2 on the
    scatter reading that body studies leave out)."""
    from emoswarm.study.experiment import Study
    from emoswarm.study.report import check_outputs

    study = Study(scenarios=("bodies-a", "bodies-b"), runs=2)
    check_outputs(study, tmp_path / "study", False, 2)  # raised ConfigError before the fix
    assert not (tmp_path / "study").exists()


@pytest.mark.parametrize(
    "scenario, overrides, cells",
    [
        ("bodies-b", {}, None),
        ("bodies-a", {}, 4),  # four buckets: every query walks the lists
        ("bodies-a", {"directed.signal_lost": "commit"}, None),
        ("bodies-a", {"robots.radius": 0.0}, None),  # avoidance alone: the grid, no bodies
        ("bodies-a", {"robots.avoidance_range": 0.0, "robots.max_turn": math.pi}, None),
        ("bodies-a", {"robots.radius": 0.0, "robots.avoidance_range": 0.0}, None),  # no grid
        ("bodies-b", {"release.scatter": 6.0, "radio.range_noise": 4.0}, None),
    ],
)
def test_a_recorded_run_is_the_run(scenario, overrides, cells):
    """record_run steps through the stages one after another (before_move, resolve,
    after_move: listen, steer, resolve, detect for every robot in turn), simulate_run through
    search, which runs them robot by robot in one pass: the same run either way."""
    from emoswarm.engine import record_buffers

    config = load_scenario(scenario, {"steps": 400, **overrides})
    p, bp = bodies.make_body_params(config, make_params(config, BUILTIN["hl"]))
    if cells is not None:
        bp = bp._replace(cells=cells)
    for run in range(2):
        curve = np.zeros(p.steps)
        rec = record_buffers(p)
        got = bodies.record_run(p, bp, 4, run, curve, rec, np.zeros((p.steps + 1, p.robots)))
        want_curve = np.zeros((1, p.steps))
        want = bodies.simulate_runs(p, bp, 4, np.array([run]), want_curve)[0]
        assert np.array_equal(got, want) and np.array_equal(curve, want_curve[0])
        assert want[0] > 0  # prey was removed: the runs did something to compare


def _body_grid(n: int, cells: int) -> tuple:
    """bodies-a's BodyParams with ``cells`` buckets, and an empty grid for n robots
    (head with the two mirrored buckets, items, geo)."""
    config = load_scenario("bodies-a", {"steps": 5})
    _, bp = bodies.make_body_params(config, make_params(config, BUILTIN["hl"]))
    return (
        bp._replace(cells=cells),
        np.zeros(cells + 2, np.int32),
        np.zeros(2 * n, np.int32),
        np.zeros(6),
    )


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    cells=st.sampled_from([4, 64, 4096]),
    seed=st.integers(0, 2**32 - 1),
    spread=st.sampled_from([0.3, 3.0, 300.0]),
)
def test_gather_lists_exactly_the_bodies_within_reach(n, cells, seed, spread):
    """_gather (the grid's query, with its shortcut for a robot alone in its nine buckets)
    lists each body within sqrt(close2) of a robot, and no other, whatever the hash
    collisions; a body may appear twice, never one out of reach, never the robot itself."""
    bp, head, items, geo = _body_grid(n, cells)
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, spread, n)
    y = rng.normal(0.0, spread, n)
    x[n // 2 :] = x[: n - n // 2] + rng.uniform(-2.0, 2.0, n - n // 2)  # near pairs
    bodies.bin_bodies(bp, x, y, head, items, geo)
    out = np.zeros(9 * n + 10, np.int32)
    d2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    for i in range(n):
        m = bodies._gather(bp.close2, x, y, i, head, items, int(geo[1]), out, 0, out.size - 1)
        listed = set(out[:m].tolist())
        assert m >= len(listed)
        assert listed == {j for j in range(n) if j != i and d2[i, j] <= bp.close2}


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    cells=st.sampled_from([4, 64, 1024]),
    seed=st.integers(0, 2**32 - 1),
    spread=st.sampled_from([0.5, 5.0, 500.0]),
)
def test_the_body_grid_lists_every_robot_once_in_its_bucket(n, cells, seed, spread):
    """bin_bodies' linked lists, binned twice (the second time empties only the buckets the
    first used): each bucket lists exactly the robots whose cell hashes to it, each once."""
    bp, head, items, geo = _body_grid(n, cells)  # head not yet emptied: geo[2] == 0 says so
    rng = np.random.default_rng(seed)
    for _ in range(2):
        x = rng.normal(0.0, spread, n)
        y = rng.normal(0.0, spread, n)
        bodies.bin_bodies(bp, x, y, head, items, geo)
        inv, mask = geo[0], int(geo[1])
        want = [
            (int(np.floor(x[i] * inv)) + int(np.floor(y[i] * inv)) * bodies.ROW_HASH) & mask
            for i in range(n)
        ]
        for b in range(cells):
            listed, j = [], head[b]
            while j >= 0 and len(listed) <= n:
                listed.append(int(j))
                j = items[j]
            assert sorted(listed) == [i for i in range(n) if want[i] == b]


@settings(max_examples=200, deadline=None)
@given(v=st.one_of(st.floats(-1e6, 1e6), st.integers(-(2**40), 2**40).map(float)))
def test_cell_low32_is_the_floor_low_bits(v):
    """bin_bodies' cell coordinates (_cell_low32): the low 32 bits of floor(v), negative
    cells and whole numbers included, as the int64 conversion gave them."""
    assert int(bodies._cell_low32(v)) == int(math.floor(v)) & 0xFFFFFFFF


def test_cell_low32_clamps_far_cells():
    limit = int(bodies._CELL_LIMIT)
    assert int(bodies._cell_low32(1e300)) == limit & 0xFFFFFFFF
    assert int(bodies._cell_low32(-1e300)) == -limit & 0xFFFFFFFF


@pytest.mark.parametrize("max_turn", [0.1, 0.5, 1.2, 2.5])
def test_turns_are_each_robots_draw_turned(max_turn):
    """_turns (two vectorised loops, the draw's counter as a running sum) gives robot i the
    turn of its own draw: rng.turn of max_turn * (2 u - 1), u = draw(key, i, STREAM_TURN)."""
    from emoswarm.engine.rng import STREAM_TURN, draw, run_key, step_key, turn

    halvings = bodies._halvings(max_turn)
    key = np.uint64(step_key(np.uint64(run_key(11, 2)), np.uint64(7)))
    c, s = np.zeros(37), np.zeros(37)
    bodies._turns(key, max_turn, halvings, c, s)
    for i in range(37):
        want = turn(max_turn * (2.0 * draw(key, i, STREAM_TURN) - 1.0), halvings)
        assert (c[i], s[i]) == want

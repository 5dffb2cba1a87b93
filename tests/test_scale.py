"""The grid kernel at scale: many cells, the parallel swarm step, and the previous engine's results.

- On a field with many grid cells (case A grown to hundreds of robots), the kernel still agrees
  exactly with the plain reference step (tests/reference.py), which scans everything.
- One big swarm stepped in parallel chunks (``simulate_swarm``) gives exactly the run that the
  sequential path gives.
- The study's removed_pct matches in distribution what the engine before the grids gave
  (tests/data/engine_v1_removed_pct.json: 200 runs per cell, seed 20261214), by a two-sample
  KS test on 200 fresh runs per cell under another seed.
- The study's removed_pct and invite steps match in distribution what the engine before the
  polynomial headings gave (libm float64 sine and cosine of a uniform angle):
  tests/data/engine_v2_per_run.json, 200 runs per cell at seed 20261214, written by
  ``python tests/test_scale.py --write-baseline`` at commit 2b63138, before the random stream
  changed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ks_2samp

from emoswarm import engine
from emoswarm.config import load_scenario
from emoswarm.engine import kernel, make_params, run_batch
from emoswarm.engine.kernel import SCRATCH, initial_state, step
from emoswarm.engine.rng import run_key
from emoswarm.heuristics import BUILTIN
from reference import reference_step

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from scale import scaled_config  # noqa: E402

DATA = Path(__file__).parent / "data" / "engine_v1_removed_pct.json"
DATA_V2 = Path(__file__).parent / "data" / "engine_v2_per_run.json"
CELLS = [(s, h) for s in ("paper-a", "paper-b") for h in ("rs", "rsii", "hl")]


@pytest.mark.parametrize("heuristic", ["rsii", "hl"])
def test_kernel_matches_reference_on_a_many_celled_field(heuristic):
    config = scaled_config(480, steps=150).replace(
        {"invite.range": 8.0, "robots.step_length": 1.5, "release.scatter": 10.0}
    )
    p = make_params(config, BUILTIN[heuristic])
    assert p.invite_cells >= 5 and p.patch_cells >= 5 and p.near_cells >= 5
    key = np.uint64(run_key(7, 1))
    s = initial_state(p, key)
    seen_inviting = seen_grazing = False
    for t in range(p.steps):
        expected = reference_step(p, s, key, t)
        step(p, s, key, t)
        for name, a, b in zip(s._fields, s, expected, strict=True):
            if name in SCRATCH:
                continue
            assert np.array_equal(a, b), f"step {t}: {name} differs"
        seen_inviting |= bool(s.inviting.any())
        seen_grazing |= bool((s.behaviour == kernel.GRAZING).any())
    assert seen_grazing and (seen_inviting or heuristic == "rs")


def test_parallel_swarm_step_gives_the_sequential_run():
    config = scaled_config(3000, steps=300)
    p = make_params(config, BUILTIN["rsii"])
    seq_curve = np.zeros(p.steps)
    par_curve = np.zeros(p.steps)
    seq = kernel.simulate_run(p, 11, 2, seq_curve)
    par = kernel.simulate_swarm(p, 11, 2, par_curve, 16)
    assert seq[0] > 0 and seq[1] > 0  # prey removed, invites sent
    assert np.array_equal(seq, par)
    assert np.array_equal(seq_curve, par_curve)


def test_batch_of_one_big_swarm_matches_a_batch_of_many_runs(monkeypatch):
    """run_batch picks the swarm path for a lone big run; the run's outcome is the same."""
    monkeypatch.setattr(engine, "SWARM_ROBOTS", 5000)
    config = scaled_config(6000, steps=60)
    one = run_batch(config, BUILTIN["hl"], [3], seed=5, threads=2)
    many = run_batch(config, BUILTIN["hl"], [3, 4], seed=5, threads=2)
    assert one.prey_removed[0] == many.prey_removed[0]
    assert np.array_equal(one.curves[0], many.curves[0])


def test_study_matches_the_previous_engine_in_distribution():
    stored = json.loads(DATA.read_text())
    runs = stored["runs"]
    for cell, before in stored["removed_pct"].items():
        scenario, h = cell.split("/")
        r = run_batch(load_scenario(scenario), BUILTIN[h], runs, seed=stored["seed"] + 1)
        now = 100.0 * r.prey_removed / r.prey_total
        res = ks_2samp(before, now)
        assert res.pvalue > 0.001, f"{cell}: KS D = {res.statistic:.3f}, p = {res.pvalue:.2g}"


def test_study_matches_the_engine_before_the_polynomial_headings():
    """The heading stream changed (MODEL.md, "Headings"); the study's distributions did not."""
    stored = json.loads(DATA_V2.read_text())
    runs = stored["runs"]
    for cell, before in stored["cells"].items():
        scenario, h = cell.split("/")
        # another seed: fresh prey layouts too, so the two samples are independent
        r = run_batch(load_scenario(scenario), BUILTIN[h], runs, seed=stored["seed"] + 1)
        now = {"removed_pct": 100.0 * r.prey_removed / r.prey_total, "invite_steps": r.invite_steps}
        for what, values in now.items():
            if np.ptp(before[what]) == 0 and np.ptp(values) == 0:
                assert before[what][0] == values[0], f"{cell} {what}"
                continue
            res = ks_2samp(before[what], values)
            assert res.pvalue > 0.001, (
                f"{cell} {what}: KS D = {res.statistic:.3f}, p = {res.pvalue:.2g}"
            )


def write_baseline(path: Path = DATA_V2, runs: int = 200, seed: int = 20261214) -> None:
    """Per-run removed_pct and invite steps of the study's six cells, as this engine gives them."""
    import subprocess

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    cells = {}
    for scenario, h in CELLS:
        r = run_batch(load_scenario(scenario), BUILTIN[h], runs, seed=seed)
        cells[f"{scenario}/{h}"] = {
            "removed_pct": [round(float(v), 6) for v in 100.0 * r.prey_removed / r.prey_total],
            "invite_steps": [int(v) for v in r.invite_steps],
        }
    meta = {"seed": seed, "runs": runs, "engine": f"commit {commit}, libm float64 headings"}
    path.write_text(json.dumps({**meta, "cells": cells}), encoding="utf-8")


if __name__ == "__main__" and "--write-baseline" in sys.argv:
    write_baseline()

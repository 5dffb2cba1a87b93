"""The Mesa 3 model of benchmarks/ is an independent implementation: its results match the engine's.

Two-sample KS tests of removed_pct on case A shrunk to a quarter (CONFIG), 60 runs each; and
a control showing that the same test rejects a different model (an invite range of 10
instead of 30), so that agreement is not for want of power.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ks_2samp

from emoswarm.config import load_scenario
from emoswarm.engine import run_batch
from emoswarm.heuristics import BUILTIN

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from mesa_model import SHUT_DOWN, SwarmModel, run_mesa  # noqa: E402

RUNS = 60
# Case A shrunk to a quarter: half the field edge, half the robots and prey, 600 steps.
CONFIG = load_scenario(
    "paper-a",
    {
        "field.size": 20.0,
        "robots.count": 30,
        "release.points": [[0.0, 0.0], [20.0, 20.0]],
        "prey.patches": [{"count": 1, "content": 1450.0}, {"count": 2, "content": 25.0}],
        "steps": 600,
    },
)


def mesa_pct(heuristic: str, runs: int = RUNS) -> np.ndarray:
    return np.array(
        [run_mesa(CONFIG, BUILTIN[heuristic], 500 + r)["removed_pct"] for r in range(runs)]
    )


def engine_pct(heuristic: str, runs: int = RUNS) -> np.ndarray:
    r = run_batch(CONFIG, BUILTIN[heuristic], runs, seed=77)
    return 100.0 * r.prey_removed / r.prey_total


@functools.cache
def mesa_pct_cached(heuristic: str) -> np.ndarray:
    return mesa_pct(heuristic)


@pytest.mark.parametrize("heuristic", ["rs", "rsii", "hl"])
def test_mesa_matches_engine_in_distribution(heuristic):
    mesa, engine = mesa_pct_cached(heuristic), engine_pct(heuristic)
    res = ks_2samp(mesa, engine)
    assert res.pvalue > 0.01, f"{heuristic}: KS D = {res.statistic:.3f}, p = {res.pvalue:.3g}"


def test_the_ks_check_can_fail():
    """Against an engine whose invites reach a third as far, the same test rejects."""
    shorter = load_scenario(CONFIG, {"invite.range": 10.0})
    r = run_batch(shorter, BUILTIN["hl"], RUNS, seed=77)
    res = ks_2samp(mesa_pct_cached("hl"), 100.0 * r.prey_removed / r.prey_total)
    assert res.pvalue < 0.01, f"KS D = {res.statistic:.3f}, p = {res.pvalue:.3g}"


def test_mesa_model_keeps_the_invariants():
    model = SwarmModel(CONFIG, BUILTIN["rsii"], seed=3)
    total = CONFIG.prey_total
    for _ in range(200):
        model.step()
        for r in model.robots:
            assert 1.0 <= r.hunger <= 100.0 and 1.0 <= r.loneliness <= 100.0
            assert 0.0 <= r.load <= CONFIG.robots.capacity
            assert r.behaviour != SHUT_DOWN or r.load == CONFIG.robots.capacity
        left = sum(p.left for p in model.patches)
        assert left >= 0.0 and abs(total - left - model.removed) < 1e-9

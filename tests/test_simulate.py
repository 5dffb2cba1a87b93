"""The Python API: simulate() tables, overrides, single runs recomputed alone."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import emoswarm
from emoswarm.config import ConfigError
from emoswarm.simulate import COLUMNS, efficiency


def test_table_columns_and_types():
    table = emoswarm.simulate("paper-a", heuristic="rsii", runs=12, seed=3, steps=400)
    assert list(table.columns) == list(COLUMNS)
    assert len(table) == 12 and (table["run"] == np.arange(12)).all()
    assert (table["scenario"] == "paper-a").all() and (table["heuristic"] == "rsii").all()
    assert np.allclose(table["removed_pct"], 100 * table["prey_removed"] / table["prey_total"])
    assert table["steps_to_half"].dtype == pd.Int64Dtype()
    assert (table["prey_total"] == 6000).all()


def test_any_run_recomputed_alone_is_identical():
    full = emoswarm.simulate("paper-b", heuristic="hl", runs=10, seed=1, steps=500)
    alone = emoswarm.simulate("paper-b", heuristic="hl", runs=[6], seed=1, steps=500)
    pd.testing.assert_frame_equal(full.iloc[[6]].reset_index(drop=True), alone)
    with_bar = emoswarm.simulate(
        "paper-b", heuristic="hl", runs=range(10), seed=1, steps=500, progress=True
    )
    pd.testing.assert_frame_equal(full, with_bar)


def test_overrides_as_dict_and_keywords():
    a = emoswarm.simulate("paper-a", "rsii", runs=3, overrides={"robots.count": 10, "steps": 50})
    b = emoswarm.simulate("paper-a", "rsii", runs=3, robots__count=10, steps=50)
    pd.testing.assert_frame_equal(a, b)
    c = emoswarm.simulate("paper-a", "hl", runs=3, steps=50, heuristic__hunger_threshold=10)
    assert len(c) == 3
    with pytest.raises(ConfigError, match="robots.count"):
        emoswarm.simulate("paper-a", runs=2, robots__count=-1)
    with pytest.raises(ConfigError, match="hunger_threshold"):
        emoswarm.simulate("paper-a", runs=2, heuristic__hunger_threshold=500)


def test_steps_to_half_is_first_step_reaching_half():
    res = emoswarm.simulate_result("paper-b", "rsii", runs=30, seed=2)
    half = res.table["prey_total"].iloc[0] / 2
    for row, curve in zip(res.table.itertuples(), res.curves, strict=True):
        reached = np.flatnonzero(curve >= half)
        if reached.size:
            assert row.steps_to_half == reached[0] + 1
        else:
            assert pd.isna(row.steps_to_half)
    assert res.table["steps_to_half"].notna().any()


def test_efficiency_is_infinite_without_invites():
    nu = efficiency(np.array([10.0, 0.0, 30.0]), np.array([0, 0, 30]), 0.05)
    assert np.isinf(nu[0]) and np.isinf(nu[1]) and nu[2] == pytest.approx(20.0)


def test_load_scenario_is_exported():
    cfg = emoswarm.load_scenario("paper-a", {"robots.count": 30})
    assert isinstance(cfg, emoswarm.Config) and cfg.robots.count == 30


def test_zero_runs_is_refused_as_on_the_command_line():
    from emoswarm.config import ConfigError

    for runs in (0, [], range(0)):
        with pytest.raises(ConfigError, match="no run to simulate"):
            emoswarm.simulate("paper-a", heuristic="hl", runs=runs, steps=5)

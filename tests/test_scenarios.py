"""Every shipped scenario file is walked, so none can be forgotten: it loads, runs and conserves prey."""

from __future__ import annotations

import numpy as np
import pytest

from emoswarm.config import list_scenarios, load_scenario
from emoswarm.engine import run_batch
from emoswarm.heuristics import BUILTIN


@pytest.mark.parametrize("name", sorted(list_scenarios()))
def test_shipped_scenario_runs(name):
    config = load_scenario(name)
    assert config.name == name and list_scenarios()[name]
    short = config.replace({"steps": 200})
    for h in BUILTIN.values():
        res = run_batch(short, h, 4, seed=1, record=1)
        rec = res.records[0]
        assert np.allclose(rec.prey_left[-1].sum() + res.prey_removed[0], config.prey_total)
        assert rec.x.shape == (201, config.robots.count)

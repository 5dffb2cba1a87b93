"""The store: atomic files, recorded runs with their meta, the run folder's chunks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from emoswarm.engine import Record
from emoswarm.simulate import simulate_result
from emoswarm.store import (
    RecordedRun,
    load_record,
    missing_chunks,
    read_run_chunks,
    run_chunk_path,
    save_record,
    write_table,
)


def test_load_record_is_one_object_carrying_its_meta(tmp_path: Path) -> None:
    res = simulate_result("paper-a", "hl", runs=[3], seed=2, record=1, steps=30)
    path = tmp_path / "run-00003.npz"
    save_record(res.records[0], path, {"scenario": "paper-a", "heuristic": "hl", "seed": 2})
    rec = load_record(path)
    assert isinstance(rec, RecordedRun) and isinstance(rec, Record)
    assert rec.meta["heuristic"] == "hl" and rec.meta["seed"] == 2 and rec.meta["run"] == 3
    assert rec.meta["behaviours"][0] == "random search"
    assert rec.run == 3 and rec.x.shape == (31, 60)
    for key, value in res.records[0].arrays().items():
        np.testing.assert_array_equal(rec.arrays()[key], value)


def test_missing_chunks_are_the_runs_not_on_disk(tmp_path: Path) -> None:
    assert missing_chunks(tmp_path, "hl", 7, 3) == [range(0, 3), range(3, 6), range(6, 7)]
    table = pd.DataFrame({"run": [3, 4], "x": [1.0, 2.0]})
    write_table(table, run_chunk_path(tmp_path, "hl", 3, 4))
    write_table(table, run_chunk_path(tmp_path, "hl-2", 0, 1))  # another heuristic's
    assert missing_chunks(tmp_path, "hl", 7, 2) == [range(0, 2), range(2, 3), range(5, 7)]
    assert read_run_chunks(tmp_path, "hl")["run"].tolist() == [3, 4]

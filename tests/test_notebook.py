"""``examples/tutorial.ipynb``: stored without outputs, and it runs from top to bottom.

The notebook is run with nbmake (in a pytest of its own, on a copy in a temporary folder, so
that nothing is written into the tracked file or beside it) at the small sizes it takes from
``EMOSWARM_TUTORIAL_QUICK=1``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

NOTEBOOK = Path(__file__).parents[1] / "examples" / "tutorial.ipynb"


def cells() -> list[dict]:
    return json.loads(NOTEBOOK.read_text(encoding="utf-8"))["cells"]


def test_notebook_is_stored_without_outputs() -> None:
    dirty = [
        i
        for i, cell in enumerate(cells())
        if cell["cell_type"] == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, (
        f"{NOTEBOOK.name}: code cells {dirty} carry outputs or execution counts; clear them "
        "(Jupyter: Edit > Clear Outputs of All Cells) before committing"
    )


def test_notebook_covers_the_tutorial() -> None:
    source = "\n".join("".join(cell["source"]) for cell in cells())
    for needed in ("emoswarm.simulate(", '"rs", "rsii", "hl"', "Heuristic(", "overrides=",
                   "run_sweep(", "pd.read_parquet(", "render_html(", "<iframe",
                   "EMOSWARM_TUTORIAL_QUICK", "TUNING SECTION", "run_tune(",
                   "heldout.parquet"):  # fmt: skip
        assert needed in source, needed


def test_notebook_runs_with_nbmake(tmp_path: Path) -> None:
    copy = tmp_path / NOTEBOOK.name
    shutil.copyfile(NOTEBOOK, copy)
    before = NOTEBOOK.read_bytes()
    env = os.environ | {
        "EMOSWARM_TUTORIAL_QUICK": "1",
        "EMOSWARM_TUTORIAL_OUT": str(tmp_path / "out"),
    }
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--nbmake",
         "--nbmake-timeout=300", str(copy)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    assert "1 passed" in proc.stdout
    print(f"tutorial.ipynb ran in {seconds:.1f} s")
    assert NOTEBOOK.read_bytes() == before  # the tracked notebook is untouched
    out = tmp_path / "out"
    assert (out / "replay.html").stat().st_size > 10_000
    assert any((out / "sweep-4" / "runs").glob("*.parquet"))
    held = pd.read_parquet(out / "tune-4" / "heldout.parquet")  # the tuning section ran
    assert {"best", "hl", "rsii", "rs"} <= set(held.heuristic) and (held.run >= 1_000_000).all()

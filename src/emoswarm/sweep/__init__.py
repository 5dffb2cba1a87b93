"""Parameter sweeps: a sweep file -> points -> chunks of runs on Dask -> a resumable Parquet dataset.

``plan`` reads and validates sweep files and fixes the chunks and the output folder; ``run``
computes the missing chunks in-process or on a Dask cluster; ``summary`` reads the dataset back
and summarises each cell; ``plots`` draws the summaries.
"""

from emoswarm.sweep.plan import (
    CHUNK_SECONDS,
    SECONDS_PER_ROBOT_STEP,
    Chunk,
    SweepFile,
    SweepPlan,
    load_sweep,
    plan_sweep,
)
from emoswarm.sweep.run import SweepReport, compute_chunk, run_sweep
from emoswarm.sweep.summary import read_runs, summarize_sweep

__all__ = [
    "CHUNK_SECONDS",
    "SECONDS_PER_ROBOT_STEP",
    "Chunk",
    "SweepFile",
    "SweepPlan",
    "SweepReport",
    "compute_chunk",
    "load_sweep",
    "plan_sweep",
    "read_runs",
    "run_sweep",
    "summarize_sweep",
]

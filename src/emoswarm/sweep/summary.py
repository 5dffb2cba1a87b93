"""A sweep's results: the run table read back from the dataset, and one summary row per cell."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from emoswarm.config import ConfigError
from emoswarm.store import read_table
from emoswarm.study.stats import bootstrap_ci, summarize
from emoswarm.sweep.plan import RUNS_DIR, SweepPlan, chunk_path

# --------------------------------------------------------------------------- results


def read_runs(out: Path | str, plan: SweepPlan | None = None) -> pd.DataFrame:
    """The sweep's run table, ordered by point, heuristic and run."""
    out = Path(out)
    if plan is None:
        files = sorted((out / RUNS_DIR).glob("p*.parquet"))
    else:
        files = [chunk_path(out, c) for c in sorted(plan.chunks)]
    if not files:
        raise ConfigError(f"{out / RUNS_DIR}: no finished chunks")
    table = pd.concat([read_table(f) for f in files], ignore_index=True)
    order = {name: i for i, name in enumerate(plan.heuristic_names)} if plan else None
    if order is not None:
        table = table.assign(_h=table["heuristic"].map(order))
        table = table.sort_values(["point", "_h", "run"], kind="stable").drop(columns="_h")
    return table.reset_index(drop=True)


def summarize_sweep(table: pd.DataFrame, plan: SweepPlan) -> pd.DataFrame:
    """Per point and heuristic: removed_pct and nu (mean, median, 95 % CIs), runs reaching 50 %."""
    rows = []
    for (point, _), cell in table.groupby(["point", "heuristic"], sort=False):
        base = summarize(cell).iloc[0].to_dict()
        nu = cell["nu"].to_numpy(dtype=np.float64)
        finite = nu[np.isfinite(nu)]
        lo, hi = bootstrap_ci(finite) if finite.size else (float("nan"), float("nan"))
        params = plan.params.iloc[int(point)].to_dict()
        rows.append({**params, **base, "nu_mean_ci_low": lo, "nu_mean_ci_high": hi})
    summary = pd.DataFrame(rows)
    for col in plan.params:
        summary[col] = summary[col].astype(plan.params[col].dtype)
    return summary

"""Statistics of run tables: per-cell summaries with confidence intervals.

nu is infinite in a run without invites (random search always): such runs are counted apart
(``no_invite_runs``) and kept out of nu's mean; its median includes them, as infinity.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

__all__ = ["bootstrap_ci", "summarize"]

CONFIDENCE = 0.95
RESAMPLES = 2000
HALF = 50.0


def bootstrap_ci(
    values: np.ndarray, statistic=np.mean, seed: int = 0, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Percentile bootstrap CI of a statistic; (nan, nan) for fewer than two values."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2 or np.all(values == values[0]):
        v = float(statistic(values)) if values.size else float("nan")
        return (v, v) if values.size else (float("nan"), float("nan"))
    res = stats.bootstrap(
        (values,),
        statistic,
        n_resamples=RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
        vectorized=False,
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarize(table: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, heuristic): removed_pct mean/median with 95 % CIs, nu, counts."""
    rows = []
    for (scenario, heuristic), cell in table.groupby(["scenario", "heuristic"], sort=False):
        pct = cell["removed_pct"].to_numpy(dtype=np.float64)
        nu = cell["nu"].to_numpy(dtype=np.float64)
        finite = nu[np.isfinite(nu)]
        lo, hi = bootstrap_ci(pct)
        rows.append(
            {
                "scenario": scenario,
                "heuristic": heuristic,
                "runs": int(pct.size),
                "removed_pct_mean": float(pct.mean()),
                "removed_pct_ci_low": lo,
                "removed_pct_ci_high": hi,
                "removed_pct_median": float(np.median(pct)),
                "runs_reaching_50": int((pct >= HALF).sum()),
                "nu_median": float(np.median(nu)),
                "nu_mean_finite": float(finite.mean()) if finite.size else float("nan"),
                "no_invite_runs": int((~np.isfinite(nu)).sum()),
            }
        )
    return pd.DataFrame(rows)

"""Statistics: summaries, intervals, Holm correction and pairwise tests on known data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from emoswarm.study.stats import (
    bootstrap_ci,
    bootstrap_two_sample_ci,
    cell_statistics,
    count_ci,
    holm,
    pairwise_tests,
    summarize,
)


def _table(cells: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]) -> pd.DataFrame:
    parts = []
    for (scenario, heuristic), (pct, nu) in cells.items():
        parts.append(
            pd.DataFrame(
                {"scenario": scenario, "heuristic": heuristic, "removed_pct": pct, "nu": nu}
            )
        )
    return pd.concat(parts, ignore_index=True)


def test_holm_matches_hand_computation() -> None:
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> monotone 0.06
    got = holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(got, [0.03, 0.06, 0.06, 0.02])
    assert holm([0.6, 0.7]).max() == 1.0
    assert holm([]).size == 0


def test_count_ci_brackets_the_count() -> None:
    lo, hi = count_ci(250, 500)
    assert lo < 250 < hi
    assert hi - lo == pytest.approx(2 * 1.96 * np.sqrt(500 * 0.25), rel=0.02)
    lo0, hi0 = count_ci(0, 20)
    assert lo0 == pytest.approx(0.0, abs=1e-9) and hi0 > 0


def test_bootstrap_intervals_cover_the_truth() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(10.0, 1.0, 400)
    lo, hi = bootstrap_ci(x)
    assert lo < 10.0 < hi and hi - lo < 0.4
    y = rng.normal(7.0, 1.0, 400)
    lo, hi = bootstrap_two_sample_ci(x, y, lambda a, b: np.mean(a) - np.mean(b))
    assert lo < 3.0 < hi
    assert bootstrap_ci(np.array([3.0, 3.0, 3.0])) == (3.0, 3.0)


def test_summarize_keeps_its_columns_and_counts_no_invite_runs() -> None:
    inf = np.inf
    t = _table(
        {
            ("a", "rs"): (np.array([1.0, 2.0, 60.0]), np.array([inf, inf, inf])),
            ("a", "hl"): (np.array([50.0, 70.0, 10.0]), np.array([100.0, inf, 300.0])),
        }
    )
    s = summarize(t)
    assert list(s.columns) == [
        "scenario",
        "heuristic",
        "runs",
        "removed_pct_mean",
        "removed_pct_ci_low",
        "removed_pct_ci_high",
        "removed_pct_median",
        "runs_reaching_50",
        "nu_median",
        "nu_mean_finite",
        "no_invite_runs",
    ]
    hl = s[s["heuristic"] == "hl"].iloc[0]
    assert hl["runs_reaching_50"] == 2 and hl["no_invite_runs"] == 1
    assert hl["nu_mean_finite"] == 200.0 and hl["nu_median"] == 300.0
    rs = s[s["heuristic"] == "rs"].iloc[0]
    assert np.isinf(rs["nu_median"]) and np.isnan(rs["nu_mean_finite"])
    full = cell_statistics(t)
    assert list(full.columns[: len(s.columns)]) == list(s.columns)
    assert (full["runs_reaching_50_ci_low"] <= full["runs_reaching_50"]).all()
    assert (full["runs_reaching_50"] <= full["runs_reaching_50_ci_high"]).all()


def test_pairwise_tests_find_a_real_difference_and_not_a_false_one() -> None:
    rng = np.random.default_rng(2)
    inf = np.full(200, np.inf)
    t = _table(
        {
            ("a", "rs"): (rng.uniform(0, 10, 200), inf),
            ("a", "rsii"): (rng.uniform(40, 60, 200), rng.uniform(19, 21, 200)),
            ("a", "hl"): (rng.uniform(40, 60, 200), rng.uniform(500, 900, 200)),
        }
    )
    tests = pairwise_tests(t)
    pct = tests[tests["metric"] == "removed_pct"].set_index(["a", "b"])
    assert pct.loc[("rs", "rsii"), "p_holm"] < 1e-10
    assert pct.loc[("rs", "rsii"), "vargha_delaney_a"] == 0.0
    assert pct.loc[("rs", "rsii"), "rank_biserial"] == -1.0
    assert pct.loc[("rsii", "hl"), "p_holm"] > 0.01  # same distribution
    assert (tests["p_holm"] >= tests["p"]).all()
    nu = tests[tests["metric"] == "nu"]
    assert len(nu) == 1 and set(nu[["a", "b"]].iloc[0]) == {"rsii", "hl"}  # rs has no finite nu

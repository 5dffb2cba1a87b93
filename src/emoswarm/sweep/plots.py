"""Figures of a sweep's summary: heatmaps for two swept keys, line plots with bands for one.

Each figure has one panel per heuristic. Heatmaps show the mean % of prey removed and the
median nu per point; a cell whose median nu is infinite (most runs sent no invite, as in random
search) is left blank and marked "inf". Points that do not fill a grid (a Latin hypercube
sample, an explicit list) are drawn as coloured dots instead. Line plots show the mean with its
95 % bootstrap confidence interval as a band.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from emoswarm.store import atomic_write  # noqa: E402

__all__ = ["plot_sweep"]

# (column, label, (band low, band high) columns) for the line plots
LINES = (
    (
        "removed_pct_mean",
        "prey removed [%] (mean, 95 % CI)",
        ("removed_pct_ci_low", "removed_pct_ci_high"),
    ),
    ("nu_mean_finite", "nu (mean of finite runs, 95 % CI)", ("nu_mean_ci_low", "nu_mean_ci_high")),
)
# (column, label) for the heatmaps
MAPS = (("removed_pct_mean", "mean prey removed [%]"), ("nu_median", "median nu"))


def _save(fig: plt.Figure, path: Path) -> Path:
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return path


def _positions(values: pd.Series) -> tuple[np.ndarray, list]:
    """Numeric values as they are; anything else as categories in order of appearance."""
    if pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values):
        return values.to_numpy(dtype=np.float64), []
    cats = list(dict.fromkeys(values.tolist()))
    return np.array([cats.index(v) for v in values], dtype=np.float64), cats


def _axis_values(values: pd.Series) -> list:
    """A heatmap axis: sorted numbers, or categories in order of appearance."""
    if _positions(values)[1]:
        return list(dict.fromkeys(values.tolist()))
    return sorted(values.unique().tolist())


def _line_plots(summary: pd.DataFrame, key: str, out: Path) -> list[Path]:
    heuristics = list(dict.fromkeys(summary["heuristic"]))
    fig, axes = plt.subplots(1, len(LINES), figsize=(5.5 * len(LINES), 4), squeeze=False)
    for ax, (col, label, (lo, hi)) in zip(axes[0], LINES, strict=True):
        for h in heuristics:
            cell = summary[summary["heuristic"] == h]
            x, cats = _positions(cell[key])
            order = np.argsort(x, kind="stable")
            y = cell[col].to_numpy(dtype=np.float64)[order]
            ax.plot(x[order], y, marker="o", label=h)
            ax.fill_between(
                x[order],
                cell[lo].to_numpy(dtype=np.float64)[order],
                cell[hi].to_numpy(dtype=np.float64)[order],
                alpha=0.25,
            )
            if cats:
                ax.set_xticks(range(len(cats)), [str(c) for c in cats])
        ax.set_xlabel(key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(title="heuristic")
    fig.suptitle(f"sweep over {key}")
    return [_save(fig, out / "lines.png")]


def _is_grid(cell: pd.DataFrame, kx: str, ky: str) -> bool:
    pairs = list(zip(cell[kx], cell[ky], strict=True))
    return len(set(pairs)) == len(pairs) == cell[kx].nunique() * cell[ky].nunique()


def _heatmaps(summary: pd.DataFrame, keys: tuple[str, str], out: Path) -> list[Path]:
    kx, ky = keys
    heuristics = list(dict.fromkeys(summary["heuristic"]))
    paths = []
    for col, label in MAPS:
        fig, axes = plt.subplots(
            1, len(heuristics), figsize=(4.8 * len(heuristics), 4), squeeze=False
        )
        values = summary[col].to_numpy(dtype=np.float64)
        finite = values[np.isfinite(values)]
        vmin, vmax = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
        image = None
        for ax, h in zip(axes[0], heuristics, strict=True):
            cell = summary[summary["heuristic"] == h]
            if _is_grid(cell, kx, ky):
                xs, ys = _axis_values(cell[kx]), _axis_values(cell[ky])
                grid = np.full((len(ys), len(xs)), np.nan)
                for _, r in cell.iterrows():
                    grid[ys.index(r[ky]), xs.index(r[kx])] = float(r[col])
                shown = np.where(np.isfinite(grid), grid, np.nan)
                image = ax.imshow(
                    shown, origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis"
                )
                for (yi, xi), v in np.ndenumerate(grid):
                    text = "inf" if np.isinf(v) else ("" if np.isnan(v) else f"{v:.1f}")
                    ax.text(xi, yi, text, ha="center", va="center", color="w", fontsize=8)
                ax.set_xticks(range(len(xs)), [str(v) for v in xs])
                ax.set_yticks(range(len(ys)), [str(v) for v in ys])
            else:
                x, xc = _positions(cell[kx])
                y, yc = _positions(cell[ky])
                v = cell[col].to_numpy(dtype=np.float64)
                ok = np.isfinite(v)
                image = ax.scatter(x[ok], y[ok], c=v[ok], vmin=vmin, vmax=vmax, cmap="viridis")
                if not ok.all():
                    ax.scatter(x[~ok], y[~ok], marker="x", color="k", label="inf (no invites)")
                    ax.legend(loc="best", fontsize=8)
                if xc:
                    ax.set_xticks(range(len(xc)), [str(c) for c in xc])
                if yc:
                    ax.set_yticks(range(len(yc)), [str(c) for c in yc])
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            ax.set_title(h)
        if image is not None:
            fig.colorbar(image, ax=axes[0].tolist(), label=label)
        paths.append(_save(fig, out / f"heatmap-{col.split('_')[0]}.png"))
    return paths


def plot_sweep(summary: pd.DataFrame, keys: tuple[str, ...], out: Path) -> list[Path]:
    """The sweep's figures in ``out``: line plots for one key, heatmaps for two, none otherwise."""
    out = Path(out)
    if len(keys) == 1:
        return _line_plots(summary, keys[0], out)
    if len(keys) == 2:
        return _heatmaps(summary, (keys[0], keys[1]), out)
    return []

"""What the viewer shows: one recorded run with its labels, from a fresh simulation or from disk.

A :class:`Replay` is the common input of the animation and the HTML page. It is built either by
re-running a run with recording on (a recorded run equals the same run unrecorded, so its final
% removed is the run's ``removed_pct``) or from ``DIR/records/<heuristic>/run-RRRRR.npz``
written by ``emoswarm run --record K --out DIR``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emoswarm.config import ConfigError
from emoswarm.engine import Record
from emoswarm.heuristics import check_distinct, resolve_heuristic
from emoswarm.simulate import resolve, simulate_result
from emoswarm.store import load_record

__all__ = [
    "CATEGORIES",
    "Replay",
    "categories",
    "from_records",
    "from_simulation",
    "recorded_heuristics",
    "recorded_runs",
]

#: What the viewer colours a robot by: the engine's behaviours, with grazing split by the
#: inviting flag ("a grazing robot invites ..."), in drawing-code order 0..4.
CATEGORIES = ("random search", "directed search", "grazing", "inviting", "shut down")


def categories(behaviour: np.ndarray, inviting: np.ndarray) -> np.ndarray:
    """Per robot and step, the index into :data:`CATEGORIES` (uint8)."""
    b = np.asarray(behaviour)
    code = np.where(b == 3, 4, b)
    code = np.where((b == 2) & np.asarray(inviting, dtype=bool), 3, code)
    return code.astype(np.uint8)


@dataclass(frozen=True)
class Replay:
    """One run to show: its record and what it is (scenario, heuristic, seed, run)."""

    scenario: str
    heuristic: str
    seed: int
    run: int
    field_size: float
    invite_range: float
    record: Record

    @property
    def steps(self) -> int:
        return int(self.record.x.shape[0] - 1)

    @property
    def robots(self) -> int:
        return int(self.record.x.shape[1])

    @property
    def label(self) -> str:
        return f"{self.heuristic} · run {self.run}"

    @property
    def prey_total(self) -> float:
        return float(np.asarray(self.record.prey_left[0]).sum())

    def removed_pct(self) -> np.ndarray:
        """% of the total prey removed, per step (float64[steps+1]); the last is ``removed_pct``."""
        left = np.asarray(self.record.prey_left, dtype=np.float64).sum(axis=1)
        total = self.prey_total
        return 100.0 * (total - left) / total if total > 0 else np.zeros_like(left)

    def categories(self) -> np.ndarray:
        return categories(self.record.behaviour, self.record.inviting)


def from_simulation(
    scenario: str | Path,
    heuristics: Sequence[str],
    runs: Sequence[int],
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
) -> list[Replay]:
    """Simulate and record each (heuristic, run); all share the seed, so the layout is shared."""
    resolved = [resolve(scenario, h, overrides) for h in heuristics]
    check_distinct([h for _, h in resolved], heuristics)
    out: list[Replay] = []
    for config, h in resolved:
        res = simulate_result(config, h, list(runs), seed, record=len(runs))
        for rec in res.records:
            out.append(
                Replay(
                    scenario=config.name,
                    heuristic=h.name,
                    seed=seed,
                    run=rec.run,
                    field_size=float(config.field.size),
                    invite_range=float(config.invite.range),
                    record=rec,
                )
            )
    return out


def recorded_heuristics(folder: Path) -> list[str]:
    """The heuristics with records under ``folder/records``."""
    base = Path(folder) / "records"
    if not base.is_dir():
        raise ConfigError(
            f"--from {folder}: no records/ folder; write one with "
            "`emoswarm run SCENARIO --record K --out DIR`"
        )
    return sorted(p.name for p in base.iterdir() if p.is_dir() and any(p.glob("run-*.npz")))


def recorded_runs(folder: Path, heuristic: str) -> list[int]:
    """The run indices recorded for one heuristic."""
    base = Path(folder) / "records" / heuristic
    return sorted(int(p.stem.split("-", 1)[1]) for p in base.glob("run-*.npz"))


def _recorded_name(folder: Path, name: str, available: list[str]) -> str:
    if name in available:
        return name
    try:
        canonical = resolve_heuristic(name).name
    except ConfigError:
        canonical = None
    if canonical in available:
        return canonical
    raise ConfigError(
        f"--heuristic {name!r}: not recorded in {folder}; recorded: {', '.join(available) or 'none'}"
    )


def from_records(
    folder: Path, heuristics: Sequence[str] | None = None, runs: Sequence[int] | None = None
) -> list[Replay]:
    """Recorded runs from ``folder`` (``emoswarm run --record K --out folder``).

    Without ``heuristics`` every recorded heuristic is shown; without ``runs`` the first
    recorded run of each.
    """
    folder = Path(folder)
    available = recorded_heuristics(folder)
    if not available:
        raise ConfigError(f"--from {folder}: records/ holds no recorded run")
    names = [_recorded_name(folder, h, available) for h in heuristics] if heuristics else available
    check_distinct(names, heuristics or names)
    out: list[Replay] = []
    for name in names:
        have = recorded_runs(folder, name)
        wanted = list(runs) if runs else have[:1]
        for r in wanted:
            if r not in have:
                raise ConfigError(
                    f"--run {r}: not recorded for {name} in {folder}; recorded runs: "
                    f"{', '.join(map(str, have))}"
                )
            rec = load_record(folder / "records" / name / f"run-{r:05d}.npz")
            meta = rec.meta
            out.append(
                Replay(
                    scenario=str(meta.get("scenario", "")),
                    heuristic=str(meta.get("heuristic", name)),
                    seed=int(meta.get("seed", 0)),
                    run=int(rec.run),
                    field_size=float(meta["field_size"]),
                    invite_range=float(meta["invite_range"]),
                    record=rec,
                )
            )
    steps = {p.steps for p in out}
    if len(steps) > 1:
        raise ConfigError(f"--from {folder}: recorded runs differ in steps ({sorted(steps)})")
    return out

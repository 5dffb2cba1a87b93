"""Results on disk: Parquet tables, TOML configurations and recorded runs, all written atomically.

Every file is written to a temporary name in its destination folder and renamed into place,
so an interrupted write leaves either the old file or the new one, never half of one.

A recorded run (``emoswarm run --record K``) is ``records/run-RRRRR.npz``: NumPy arrays
``x``, ``y``, ``hunger``, ``loneliness``, ``load`` (float64 [steps+1, robots]), ``behaviour``
(int8 [steps+1, robots]: 0 random search, 1 directed search, 2 grazing, 3 shut down),
``inviting`` (bool [steps+1, robots]), ``prey_left`` (float64 [steps+1, patches]), ``prey_x``,
``prey_y`` (float64 [patches]); row 0 is the state at release, row t the state after step t.
Its ``meta`` entry is a JSON string: scenario, heuristic, seed, run, field size, prey radius,
invite range, steps, robots and the behaviour names.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from emoswarm.engine import BEHAVIOURS, Record

__all__ = [
    "atomic_write",
    "load_record",
    "read_table",
    "save_record",
    "write_table",
    "write_text",
    "write_toml",
]


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` for a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are for reading by others too
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(table: pd.DataFrame, path: Path) -> None:
    atomic_write(path, lambda tmp: table.to_parquet(tmp, index=False))


def read_table(path: Path) -> pd.DataFrame:
    return pd.read_parquet(path)


def write_text(text: str, path: Path) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_toml(data: dict[str, Any], path: Path) -> None:
    write_text(tomli_w.dumps(data), path)


def save_record(record: Record, path: Path, meta: dict[str, Any]) -> None:
    """One recorded run as a compressed .npz (format in this module's docstring)."""
    full = {
        **meta,
        "run": record.run,
        "prey_radius": record.prey_radius,
        "body_radius": record.body_radius,
        "behaviours": list(BEHAVIOURS),
    }

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(full)), **record.arrays())

    atomic_write(path, write)


def load_record(path: Path) -> tuple[Record, dict[str, Any]]:
    """A recorded run and its metadata."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        arrays = {k: data[k] for k in data.files if k != "meta"}
    radius = float(meta.get("body_radius", 0.0))
    return (
        Record(
            run=int(meta["run"]),
            prey_radius=float(meta["prey_radius"]),
            body_radius=radius,
            **arrays,
        ),
        meta,
    )

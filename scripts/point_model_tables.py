"""Write tests/data/point_model_tables.json: the point model's tallies of a few runs.

tests/test_bodies.py checks that with every body option at its default the point model's
tables are unchanged by the body model. The tables must therefore come from a kernel without
the body model: the kernel branch's tip ``aad20a0``, before bodies were merged. From the root
of this repository::

    git worktree add --detach /tmp/kernel-tip aad20a0
    PYTHONPATH=/tmp/kernel-tip/src .venv/bin/python scripts/point_model_tables.py
    git worktree remove /tmp/kernel-tip

It imports only ``load_scenario``, ``run_batch`` and ``BUILTIN``, which that tree has too.
"""

from __future__ import annotations

import json
from pathlib import Path

import emoswarm
from emoswarm.config import load_scenario
from emoswarm.engine import run_batch
from emoswarm.heuristics import BUILTIN

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "point_model_tables.json"
SCENARIOS = ("paper-a", "paper-b")
HEURISTICS = ("rs", "rsii", "hl")
RUNS = [0, 1, 2, 3, 17]
SEED = 7
COLUMNS = ("prey_removed", "invite_steps", "graze_steps", "robots_full")


def main() -> None:
    print(f"emoswarm from {Path(emoswarm.__file__).parent}")
    tables = {}
    for scenario in SCENARIOS:
        config = load_scenario(scenario)
        for h in HEURISTICS:
            r = run_batch(config, BUILTIN[h], RUNS, seed=SEED)
            tables[f"{scenario}/{h}"] = {c: getattr(r, c).tolist() for c in COLUMNS}
    OUT.write_text(json.dumps(tables, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

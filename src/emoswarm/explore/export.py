"""What the app hands out: the settings as TOML files ``emoswarm run`` accepts, the run table as
Parquet, and the current run as the replay page.

The scenario file is the fully resolved configuration (what ``emoswarm run --out`` writes as
``config.toml``, usable again as a scenario); the heuristic file is the heuristic's fields
with its states as a sorted list, as ``emoswarm run`` reads with ``--heuristic FILE``.
"""

from __future__ import annotations

import html
import io

import pandas as pd
import tomli_w

from emoswarm.config import Config
from emoswarm.heuristics import Heuristic
from emoswarm.viewer import Replay, render_html
from emoswarm.viewer.replay import from_simulation

__all__ = [
    "heuristic_toml",
    "iframe",
    "replay",
    "replay_page",
    "scenario_toml",
    "table_parquet",
]


def scenario_toml(config: Config) -> str:
    """The configuration as a scenario file."""
    return tomli_w.dumps(config.to_dict())


def heuristic_toml(heuristic: Heuristic) -> str:
    """The heuristic as a heuristic file."""
    data = heuristic.model_dump(mode="json")
    data["invite_states"] = sorted(heuristic.invite_states)
    return tomli_w.dumps(data)


def table_parquet(table: pd.DataFrame) -> bytes:
    """The run table as Parquet bytes (the columns of ``emoswarm run``'s ``runs.parquet``)."""
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    return buf.getvalue()


def replay(config: Config, heuristic: Heuristic, seed: int, run: int) -> Replay:
    """The run shown, simulated with recording on (a recorded run equals the run unrecorded)."""
    return from_simulation(config, [heuristic], [run], seed)[0]


def replay_page(rep: Replay) -> str:
    """The replay page of one run (``emoswarm view``'s page, self-contained)."""
    return render_html([rep], title=f"emoswarm explore: {rep.scenario}")


def iframe(page: str, height: int = 1000, generation: int = 0) -> str:
    """The page inside an ``<iframe srcdoc>``; a new ``generation`` reloads it at step 0."""
    return (
        f'<iframe class="swarm" data-generation="{generation}" title="the swarm" '
        f'style="width:100%;height:{height}px;border:0" srcdoc="{html.escape(page, quote=True)}">'
        "</iframe>"
    )

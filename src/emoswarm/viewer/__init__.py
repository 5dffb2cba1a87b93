"""See a run: animations (GIF/MP4) and a self-contained interactive HTML replay.

The viewer sits outside the core: it calls ``simulate_result(..., record=K)`` or reads records
written by ``emoswarm run --record K``, and nothing in the core imports it.
"""

from __future__ import annotations

from emoswarm.viewer.animate import animate, frame_steps, render_png
from emoswarm.viewer.html import render_html, write_html
from emoswarm.viewer.replay import CATEGORIES, Replay, from_records, from_simulation

__all__ = [
    "CATEGORIES",
    "Replay",
    "animate",
    "frame_steps",
    "from_records",
    "from_simulation",
    "render_html",
    "render_png",
    "write_html",
]

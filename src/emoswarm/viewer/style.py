"""The viewer's colours, shared by the animation and the HTML page.

Okabe and Ito's colour-blind-safe palette: one colour per robot category, in the order of
:data:`emoswarm.viewer.replay.CATEGORIES`.
"""

from __future__ import annotations

from emoswarm.viewer.replay import CATEGORIES

__all__ = ["CATEGORY_COLOURS", "INVITE_COLOUR", "PREY_COLOUR", "palette"]

CATEGORY_COLOURS = {
    "random search": "#56B4E9",  # sky blue
    "directed search": "#E69F00",  # orange
    "grazing": "#009E73",  # bluish green
    "inviting": "#D55E00",  # vermillion
    "shut down": "#000000",  # black
}
PREY_COLOUR = "#CC79A7"  # reddish purple
INVITE_COLOUR = CATEGORY_COLOURS["inviting"]


def palette() -> list[str]:
    """The category colours in drawing-code order."""
    return [CATEGORY_COLOURS[c] for c in CATEGORIES]

"""The scale benchmark's swarm: one field holding N robots at the paper's densities.

The paper's case A has 60 robots on a 40 x 40 field (26.7 area units per robot), 2 large and
4 small patches (6000 prey, 100 per robot), and releases groups of 30 robots at single points.
``scaled_config(n)`` grows the field so that the area per robot stays the same, multiplies the
patches by n / 60 (so prey per robot and patches per area stay the same), and releases groups
of 30 at points drawn uniformly in the field. Every other parameter is the paper's.
"""

from __future__ import annotations

import math

import numpy as np

from emoswarm.config import Config, load_scenario

GROUP = 30  # robots per release point, as in case A


def scaled_config(n: int, steps: int = 1500, seed: int = 2026) -> Config:
    """Case A grown to n robots at the same densities (robots per area, prey per robot)."""
    base = load_scenario("paper-a")
    factor = n / base.robots.count
    size = base.field.size * math.sqrt(factor)
    points = np.random.default_rng(seed).uniform(0.0, size, (max(1, round(n / GROUP)), 2))
    patches = [
        {"count": max(1, round(g.count * factor)), "content": g.content} for g in base.prey.patches
    ]
    return base.replace(
        {
            "name": f"scaled-{n}",
            "steps": steps,
            "field.size": size,
            "robots.count": n,
            "release.points": points.tolist(),
            "prey.patches": patches,
        }
    )

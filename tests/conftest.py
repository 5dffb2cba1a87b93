"""Shared test helpers: small random configurations for property-based tests."""

from __future__ import annotations

import sys
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))

from emoswarm.config import Config, load_scenario  # noqa: E402

settings.register_profile(
    "emoswarm",
    deadline=None,
    max_examples=40,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("emoswarm")

halves = st.integers(1, 12).map(lambda k: k / 2.0)  # dyadic values keep sums exact


@st.composite
def small_configs(draw: st.DrawFn) -> Config:
    """A small field, a few robots and patches, and every open option drawn at random."""
    size = draw(st.sampled_from([10.0, 12.0]))
    points = draw(
        st.lists(
            st.tuples(st.floats(0, size), st.floats(0, size)),
            min_size=1,
            max_size=3,
        )
    )
    overrides = {
        "steps": draw(st.integers(1, 60)),
        "field.size": size,
        "robots.count": draw(st.integers(1, 14)),
        "robots.step_length": draw(st.sampled_from([0.25, 0.5, 1.0, 1.5])),
        "robots.capacity": draw(st.integers(1, 12)) * 1.0,
        "robots.graze_rate": draw(halves),
        "release.points": [list(pt) for pt in points],
        "release.scatter": draw(st.sampled_from([0.0, 1.0])),
        "prey.patches": [
            {"count": draw(st.integers(1, 3)), "content": draw(halves)},
            {"count": draw(st.integers(0, 2)), "content": draw(halves) * 4},
        ],
        "prey.radius": draw(st.sampled_from([0.5, 1.0])),
        "prey.overlap": draw(st.booleans()),
        "prey.inside": draw(st.booleans()),
        "invite.range": draw(st.sampled_from([0.0, 2.0, 5.0, 30.0])),
        "directed.signal_lost": draw(st.sampled_from(["live", "commit"])),
        "graze.on_exhausted": draw(st.sampled_from(["settle", "search"])),
        "graze.share": draw(st.sampled_from(["random", "index"])),
        "hunger.initial": draw(st.sampled_from([1.0, 50.0, 100.0])),
        "hunger.step_up": draw(st.sampled_from([0.0, 1.0, 5.0])),
        "hunger.step_down": draw(st.sampled_from([1.0, 10.0])),
        "loneliness.initial": draw(st.sampled_from([1.0, 50.0, 99.0])),
        "loneliness.step_up": draw(st.sampled_from([1.0, 5.0])),
        "loneliness.step_down": draw(st.sampled_from([1.0, 10.0])),
        "loneliness.company_radius": draw(st.sampled_from([0.5, 2.0, 4.0])),
        "loneliness.company_count": draw(st.integers(1, 3)),
    }
    return load_scenario("paper-a", overrides)

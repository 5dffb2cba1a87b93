"""Invite rules as data: a heuristic is the set of emotional states in which a grazing robot invites.

"Every robot is in one of four emotional states, depending on the value of H and L. The robot
sends an invite only when its hunger is satiated and its loneliness is high (H_L L_H)."
The four states are written ``HL-LL``, ``HL-LH``, ``HH-LL``, ``HH-LH`` (hunger low/high,
loneliness low/high). Random search invites in no state, random search-immediate invite in
all four, hunger-loneliness in ``HL-LH`` only. A researcher's own heuristic is a TOML file::

    name = "lonely-always"
    invite_states = ["HL-LH", "HH-LH"]
    hunger_threshold = 50      # H <= 50 is low (boundary = "low")
    loneliness_threshold = 50
    boundary = "low"
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from emoswarm.config import ConfigError, format_validation_error

__all__ = ["BUILTIN", "STATES", "Heuristic", "resolve_heuristic"]

#: The four emotional states in bit order: bit = 2 * hunger_high + loneliness_high.
STATES: tuple[str, ...] = ("HL-LL", "HL-LH", "HH-LL", "HH-LH")

State = Literal["HL-LL", "HL-LH", "HH-LL", "HH-LH"]


class Heuristic(BaseModel):
    """The emotional states in which a grazing robot invites, and the thresholds between them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="short name, carried into the results")
    invite_states: frozenset[State] = Field(
        default=frozenset(), description="states (of STATES) in which a grazing robot invites"
    )
    hunger_threshold: float = Field(
        50.0, ge=1, le=100, description="H above it is high, below it low"
    )
    loneliness_threshold: float = Field(
        50.0, ge=1, le=100, description="L above it is high, below it low"
    )
    boundary: Literal["low", "high"] = Field(
        "low",
        description="the paper's ranges overlap at the threshold: 'low' puts a value equal "
        "to the threshold in the low range, 'high' in the high range",
    )
    description: str = ""

    @property
    def mask(self) -> int:
        """Bit set of inviting states, bit ``2 * hunger_high + loneliness_high``."""
        return sum(1 << STATES.index(s) for s in self.invite_states)

    def invites(self, hunger: float, loneliness: float) -> bool:
        """Whether a grazing robot with these emotions invites (plain Python, for checks)."""
        if self.boundary == "low":
            hh, lh = hunger > self.hunger_threshold, loneliness > self.loneliness_threshold
        else:
            hh, lh = hunger >= self.hunger_threshold, loneliness >= self.loneliness_threshold
        return bool(self.mask >> (2 * int(hh) + int(lh)) & 1)

    def with_options(self, **options: object) -> Heuristic:
        """A validated copy with some fields changed (``hunger_threshold=40``)."""
        try:
            return Heuristic.model_validate({**self.model_dump(), **options})
        except ValidationError as exc:
            raise ConfigError(
                format_validation_error(exc, f"heuristic '{self.name}'", Heuristic)
            ) from None


BUILTIN: dict[str, Heuristic] = {
    "rs": Heuristic(
        name="rs", invite_states=frozenset(), description="random search: no invites at all"
    ),
    "rsii": Heuristic(
        name="rsii",
        invite_states=frozenset(STATES),
        description="random search-immediate invite: a robot invites whenever it is grazing",
    ),
    "hl": Heuristic(
        name="hl",
        invite_states=frozenset({"HL-LH"}),
        description="hunger-loneliness: invite only when hunger is low and loneliness high",
    ),
}

ALIASES: dict[str, str] = {
    "random-search": "rs",
    "random-search-immediate-invite": "rsii",
    "immediate-invite": "rsii",
    "hunger-loneliness": "hl",
}


def resolve_heuristic(heuristic: str | Path | Heuristic) -> Heuristic:
    """A built-in heuristic by name or alias, or one defined in a TOML file."""
    if isinstance(heuristic, Heuristic):
        return heuristic
    text = str(heuristic)
    key = ALIASES.get(text.lower(), text.lower())
    if key in BUILTIN:
        return BUILTIN[key]
    path = Path(text)
    if not path.is_file():
        names = ", ".join([*BUILTIN, *ALIASES])
        raise ConfigError(
            f"heuristic '{text}' is neither a built-in heuristic ({names}) nor a TOML file"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read heuristic file '{text}': {exc}") from exc
    data.setdefault("name", path.stem)
    try:
        return Heuristic.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(
            format_validation_error(exc, f"heuristic file '{text}'", Heuristic)
        ) from None

"""Invite rules as data: a heuristic is the set of emotional states in which a grazing robot invites.

"Every robot is in one of four emotional states, depending on the value of H and L. The robot
sends an invite only when its hunger is satiated and its loneliness is high (H_L L_H)."
The four states are written ``HL-LL``, ``HL-LH``, ``HH-LL``, ``HH-LH`` (hunger low/high,
loneliness low/high). Random search invites in no state, random search-immediate invite in
all four, hunger-loneliness in ``HL-LH`` only. A researcher's own heuristic is a TOML file::

    name = "lonely-always"     # a slug: a-z, 0-9, '-', '_'; at most 40 characters
    invite_states = ["HL-LH", "HH-LH"]   # any case: "hl-lh" is "HL-LH"
    hunger_threshold = 50      # H <= 50 is low (boundary = "low")
    loneliness_threshold = 50
    boundary = "low"
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from emoswarm.config import ConfigError, format_validation_error

__all__ = [
    "BUILTIN",
    "NAME_PATTERN",
    "NAME_RULE",
    "STATES",
    "Heuristic",
    "check_distinct",
    "environment_features",
    "resolve_heuristic",
    "resolve_heuristic_for",
    "resolve_heuristics",
]

#: A heuristic's name is a folder name in the results (``records/<name>/``), so a safe slug.
#: Names are case-insensitive: they are stored in lower case.
NAME_PATTERN = r"^[a-z0-9][a-z0-9_-]*$"
NAME_MAX = 40
NAME_RULE = (
    f"a slug of at most {NAME_MAX} characters: lower-case letters a-z, digits 0-9, '-' and '_', "
    "starting with a letter or digit (upper case is read as lower case)"
)

#: The four emotional states in bit order: bit = 2 * hunger_high + loneliness_high.
STATES: tuple[str, ...] = ("HL-LL", "HL-LH", "HH-LL", "HH-LH")

State = Literal["HL-LL", "HL-LH", "HH-LL", "HH-LH"]


class Heuristic(BaseModel):
    """The emotional states in which a grazing robot invites, and the thresholds between them."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: str = Field(
        pattern=NAME_PATTERN,
        min_length=1,
        max_length=NAME_MAX,
        description=f"short name, carried into the results and used as a folder name: {NAME_RULE}",
    )
    invite_states: frozenset[State] = Field(
        default=frozenset(),
        description="the emotional states in which a grazing robot invites (written in any case)",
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
    description: str = Field("", description="one line on what the heuristic does")

    @field_validator("name", mode="before")
    @classmethod
    def _lower_name(cls, value: Any) -> Any:
        return value.strip().lower() if isinstance(value, str) else value

    @field_validator("invite_states", mode="before")
    @classmethod
    def _upper_states(cls, value: Any) -> Any:
        if isinstance(value, list | tuple | set | frozenset):
            return [v.strip().upper() if isinstance(v, str) else v for v in value]
        return value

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
    named = "name" in data
    data.setdefault("name", path.stem)
    try:
        return Heuristic.model_validate(data)
    except ValidationError as exc:
        message = format_validation_error(exc, f"heuristic file '{text}'", Heuristic)
        if not named and any(e.get("loc") == ("name",) for e in exc.errors()):
            message += '\n  (the name comes from the file\'s name; set name = "..." in the file)'
        raise ConfigError(message) from None


def check_distinct(
    heuristics: Sequence[Heuristic | str], given: Sequence[Any] | None = None
) -> None:
    """Refuse heuristics that share a name: their runs would be mixed under one label.

    ``heuristics`` are resolved heuristics (or their names); ``given`` what the user wrote for
    each (``hl``, ``HL``, ``hunger-loneliness``, a file), named in the message. Every command
    that runs or shows several heuristics calls this.
    """
    names = [h.name if isinstance(h, Heuristic) else str(h) for h in heuristics]
    given = list(given) if given is not None else names
    repeated = [n for n in dict.fromkeys(names) if names.count(n) > 1]
    if repeated:
        parts = []
        for n in repeated:
            sources = [str(g) for g, m in zip(given, names, strict=True) if m == n]
            parts.append(f"'{n}' from {', '.join(sources)}")
        raise ConfigError(
            f"heuristic names repeat: {'; '.join(parts)}. Each heuristic runs once under its "
            'own name (a heuristic file sets it with name = "..."); drop the repeats'
        )


def resolve_heuristics(heuristics: Iterable[str | Path | Heuristic]) -> list[Heuristic]:
    """Several heuristics, resolved, with distinct names (:func:`check_distinct`)."""
    given = list(heuristics)
    resolved = [resolve_heuristic(h) for h in given]
    check_distinct(resolved, given)
    return resolved


# --------------------------------------------------------------------------- threshold maps
# A threshold map (written by ``emoswarm tune`` for an environment family) is a heuristic file
# with a [map] table: each mapped field is an intercept plus a coefficient per environment
# feature, clipped to the field's range. It answers the paper's closing sentence: thresholds
# "can depend on the configuration of the environment". Self-contained: it needs only the
# configuration it is run with.
#
#     name = "hl-map"
#     invite_states = ["HL-LH"]
#     [map.hunger_threshold]
#     intercept = 41.5
#     "robots.count" = 0.12        # per robot
#     "release.count" = -3.0       # per release point


def environment_features(config: object) -> dict[str, float]:
    """Numeric features of a configuration: every numeric dotted key, and a few counts."""
    data = config.to_dict()  # type: ignore[attr-defined]
    out: dict[str, float] = {}

    def walk(node: object, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        elif isinstance(node, int | float) and not isinstance(node, bool):
            out[prefix[:-1]] = float(node)

    walk(data, "")
    out["release.count"] = float(len(data["release"]["points"]))
    out["prey.count"] = float(sum(g["count"] for g in data["prey"]["patches"]))
    out["prey.total"] = float(sum(g["count"] * g["content"] for g in data["prey"]["patches"]))
    out["prey.largest"] = float(max(g["content"] for g in data["prey"]["patches"]))
    return out


def _map_data(text: str) -> dict | None:
    path = Path(text)
    if not (text.endswith(".toml") and path.is_file()):
        return None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read heuristic file '{text}': {exc}") from exc
    return data if isinstance(data.get("map"), dict) else None


def resolve_heuristic_for(heuristic: str | Path | Heuristic, config: object) -> Heuristic:
    """Like :func:`resolve_heuristic`; a threshold map picks its values from ``config``."""
    if isinstance(heuristic, Heuristic):
        return heuristic
    data = _map_data(str(heuristic))
    if data is None:
        return resolve_heuristic(heuristic)
    where = f"threshold map '{heuristic}'"
    mapping = data.pop("map")
    data.setdefault("name", Path(str(heuristic)).stem)
    features = environment_features(config)
    for key, terms in mapping.items():
        field = Heuristic.model_fields.get(key)
        if field is None or key not in ("hunger_threshold", "loneliness_threshold"):
            raise ConfigError(
                f"{where}: key 'map.{key}': only hunger_threshold and loneliness_threshold "
                "can be mapped"
            )
        if not isinstance(terms, dict) or "intercept" not in terms:
            raise ConfigError(f"{where}: key 'map.{key}' needs an intercept and coefficients")
        value = float(terms["intercept"])
        for feature, coef in terms.items():
            if feature == "intercept":
                continue
            if feature not in features:
                raise ConfigError(
                    f"{where}: key 'map.{key}.{feature}': unknown feature (known: "
                    f"{', '.join(sorted(features))})"
                )
            value += float(coef) * features[feature]
        data[key] = min(100.0, max(1.0, value))  # the thresholds' range, [1, 100]
    try:
        return Heuristic.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, where, Heuristic)) from None

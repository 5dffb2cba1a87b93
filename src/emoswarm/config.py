"""The configuration schema: every parameter of the model, with its unit, range and default.

A scenario is a TOML file validated against :class:`Config`. Shipped scenarios live in
``emoswarm/scenarios/*.toml`` (``paper-a``, ``paper-b``); a user's own file may start from one
with ``extends = "paper-a"`` and override any key. ``--set KEY=VALUE`` (or a dict of dotted
keys in the Python API) overrides single keys last. Every open point of the paper (see
MODEL.md) is a named option here, never a constant in the kernel.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = [
    "Config",
    "ConfigError",
    "apply_overrides",
    "list_scenarios",
    "load_scenario",
    "parse_value",
]


class ConfigError(ValueError):
    """A configuration that cannot be used: names the key, the value and what is allowed."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FieldConfig(_Section):
    size: float = Field(40.0, gt=0, description="edge of the square field [length units]")


class RobotsConfig(_Section):
    count: int = Field(60, ge=1, le=10_000_000, description="number of robots")
    step_length: float = Field(0.5, gt=0, description="length l of one step [length/step]")
    capacity: float = Field(100.0, gt=0, description="container capacity [prey units]")
    graze_rate: float = Field(1.0, gt=0, description="grazing rate R_G [prey units/step]")
    # --- robots with bodies (MODEL.md, "Robots with bodies"); all off by default ---
    radius: float = Field(
        0.0,
        ge=0,
        allow_inf_nan=False,
        description="body radius [length units]; 0 = points (the paper). Bodies never overlap "
        "(by more than 1e-6 of a diameter); grazing and shut-down robots stay as obstacles",
    )
    max_turn: float = Field(
        math.pi,
        gt=0,
        le=math.pi,
        allow_inf_nan=False,
        description="largest heading change per step [rad] in (0, pi]; pi = any heading "
        "(the paper's random walk); less makes a correlated walk and turn-limited steering",
    )
    avoidance_range: float = Field(
        0.0,
        ge=0,
        allow_inf_nan=False,
        description="a searching robot that senses another body within this gap [length "
        "units] ahead turns away (proximity sensors); 0 = off",
    )


class ReleaseConfig(_Section):
    points: list[tuple[float, float]] = Field(
        default_factory=lambda: [(0.0, 0.0), (40.0, 40.0)],
        min_length=1,
        description="release points [x, y]; robots are split evenly among them in order",
    )
    scatter: float = Field(
        0.0,
        ge=0,
        description="robots start uniformly within this radius of their release point "
        "(0 = exactly at the point)",
    )


class PatchGroup(_Section):
    count: int = Field(ge=0, description="number of patches of this kind")
    content: float = Field(gt=0, description="prey content of each patch [prey units]")


class PreyConfig(_Section):
    patches: list[PatchGroup] = Field(
        default_factory=lambda: [
            PatchGroup(count=2, content=2900.0),
            PatchGroup(count=4, content=50.0),
        ],
        min_length=1,
        description="kinds of patch; the paper's 6000 = 2 x 2900 + 4 x 50",
    )
    radius: float = Field(1.0, gt=0, description="radius of every patch [length units]")
    overlap: bool = Field(False, description="may patches overlap one another")
    inside: bool = Field(
        True, description="whole patches lie inside the field (False: only their centres do)"
    )

    @model_validator(mode="after")
    def _some_prey(self) -> PreyConfig:
        if sum(g.count for g in self.patches) == 0:
            raise ValueError("at least one patch is needed (every patches[].count is 0)")
        return self


class InviteConfig(_Section):
    range: float = Field(30.0, ge=0, description="broadcast range of an invite [length units]")
    power: float = Field(0.05, gt=0, description="power P used per robot per inviting step")


class DirectedConfig(_Section):
    signal_lost: Literal["live", "commit"] = Field(
        "live",
        description="when no invite is heard any more: 'live' goes back to random search at "
        "once; 'commit' keeps heading for the last inviter's position until it gets there",
    )


class GrazeConfig(_Section):
    on_exhausted: Literal["settle", "search"] = Field(
        "settle",
        description="a patch runs out before the robot is full: 'settle' stays settled "
        "(the literal reading), 'search' goes back to random search",
    )
    share: Literal["random", "index"] = Field(
        "random",
        description="several robots on a patch asking for more than is left: 'random' "
        "serves them in a random order each step, 'index' by robot index",
    )


class HungerConfig(_Section):
    initial: float = Field(50.0, ge=1, le=100, description="H at release")
    step_up: float = Field(1.0, ge=0, description="rise of H in a step without grazing")
    step_down: float = Field(1.0, ge=0, description="fall of H in a step of grazing")


class LonelinessConfig(_Section):
    initial: float = Field(50.0, ge=1, le=100, description="L at release")
    step_up: float = Field(1.0, ge=0, description="rise of L in a step alone or not grazing")
    step_down: float = Field(1.0, ge=0, description="fall of L in a step grazing in company")
    company_radius: float = Field(
        2.0, ge=0, description="other grazing robots within this distance are company"
    )
    company_count: int = Field(
        1, ge=1, description="how many other grazing robots nearby make company"
    )


# --- robots with bodies: sensing, radio and physics (MODEL.md, "Robots with bodies") ---


class SensingConfig(_Section):
    detect_probability: float = Field(
        1.0,
        ge=0,
        le=1,
        allow_inf_nan=False,
        description="chance per step that a searching robot on a patch with prey notices it",
    )


class RadioConfig(_Section):
    loss_probability: float = Field(
        0.0,
        ge=0,
        le=1,
        allow_inf_nan=False,
        description="chance that an invite is lost for one listener in one step",
    )
    range_noise: float = Field(
        0.0,
        ge=0,
        allow_inf_nan=False,
        description="standard deviation [length units] of the distance a listener measures to "
        "an inviter (normal, cut at 4 sd); decides range and the nearest inviter",
    )


class PhysicsConfig(_Section):
    engine: Literal["kernel", "chipmunk"] = Field(
        "kernel",
        description="'kernel' (the Numba engine) or 'chipmunk' (pymunk bodies and contacts; "
        "slower, the independent check of the body model)",
    )


class Config(_Section):
    """One scenario: the whole model's parameters. Immutable; derive changed copies."""

    name: str = Field("custom", description="scenario name, carried into the results")
    description: str = Field("", description="one line on what the scenario is")
    steps: int = Field(1500, ge=1, le=10_000_000, description="time steps N per run")
    field: FieldConfig = Field(default_factory=FieldConfig)
    robots: RobotsConfig = Field(default_factory=RobotsConfig)
    release: ReleaseConfig = Field(default_factory=ReleaseConfig)
    prey: PreyConfig = Field(default_factory=PreyConfig)
    invite: InviteConfig = Field(default_factory=InviteConfig)
    directed: DirectedConfig = Field(default_factory=DirectedConfig)
    graze: GrazeConfig = Field(default_factory=GrazeConfig)
    hunger: HungerConfig = Field(default_factory=HungerConfig)
    loneliness: LonelinessConfig = Field(default_factory=LonelinessConfig)
    # Robots with bodies (off by default): robots.radius/max_turn/avoidance_range and these.
    sensing: SensingConfig = Field(default_factory=SensingConfig)
    radio: RadioConfig = Field(default_factory=RadioConfig)
    physics: PhysicsConfig = Field(default_factory=PhysicsConfig)

    @model_validator(mode="after")
    def _patches_fit(self) -> Config:
        if self.prey.inside and 2 * self.prey.radius > self.field.size:
            raise ValueError(
                f"prey.radius = {self.prey.radius} does not fit inside field.size = "
                f"{self.field.size} (needs 2 * radius <= size, or prey.inside = false)"
            )
        return self

    @property
    def bodies_on(self) -> bool:
        """Any option of the body model is set (else the paper's point model runs unchanged)."""
        r, s, q = self.robots, self.sensing, self.radio
        return (
            r.radius > 0
            or r.max_turn < math.pi
            or r.avoidance_range > 0
            or s.detect_probability < 1
            or q.loss_probability > 0
            or q.range_noise > 0
            or self.physics.engine != "kernel"
        )

    @property
    def prey_total(self) -> float:
        return float(sum(g.count * g.content for g in self.prey.patches))

    @property
    def patch_count(self) -> int:
        return int(sum(g.count for g in self.prey.patches))

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved configuration as plain TOML-ready data."""
        return self.model_dump(mode="json")

    def replace(self, overrides: dict[str, Any]) -> Config:
        """A validated copy with dotted-key overrides applied."""
        return _validate(apply_overrides(self.to_dict(), overrides), source="overrides")


# --------------------------------------------------------------------------- loading


def _scenario_dir() -> Any:
    return resources.files("emoswarm") / "scenarios"


def list_scenarios() -> dict[str, str]:
    """Shipped scenarios: name -> description."""
    out: dict[str, str] = {}
    for entry in sorted(_scenario_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[: -len(".toml")]] = str(data.get("description", ""))
    return out


def _read_toml(path: Path | Any, what: str) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} is not valid TOML: {exc}") from exc
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc}") from exc


def _raw_scenario(scenario: str | Path, _seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The scenario's data with ``extends`` resolved (not yet validated)."""
    text = str(scenario)
    shipped = _scenario_dir() / f"{text}.toml"
    if not text.endswith(".toml") and shipped.is_file():
        data = _read_toml(shipped, f"scenario '{text}'")
        data.setdefault("name", text)
    else:
        path = Path(text)
        if not path.is_file():
            names = ", ".join(list_scenarios())
            raise ConfigError(
                f"scenario '{text}' is neither a shipped scenario ({names}) nor a TOML file"
            )
        data = _read_toml(path, f"scenario file '{text}'")
        data.setdefault("name", path.stem)
    if text in _seen:
        raise ConfigError(f"scenario '{text}' extends itself (chain: {' -> '.join(_seen)})")
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"key 'extends' = {parent!r}: must be a scenario name or a path")
    base = _raw_scenario(parent, (*_seen, text))
    base.pop("name", None)
    base.pop("description", None)
    return _deep_merge(base, data)


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (numbers, booleans, arrays), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Set dotted keys (``robots.count``) in a copy of a nested dict.

    Missing sections are created; the schema then refuses keys it does not know, by name.
    """
    out = _deep_merge(data, {})
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.get(part, {})
            if not isinstance(child, dict):
                raise ConfigError(
                    f"key '{dotted}': '{'.'.join(parts[: depth + 1])}' = {child!r} is a value, "
                    "not a section"
                )
            node[part] = child = dict(child)
            node = child
        node[parts[-1]] = value
    return out


def _allowed(loc: tuple[Any, ...], model: Any) -> str:
    """What the schema allows at a location, for error messages."""
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields:
            keys = ", ".join(fields) if fields else ""
            return f"known keys here: {keys}" if keys else ""
        info = fields[part]
        if info.description and part == loc[-1]:
            return info.description
        model = _inner_model(info.annotation)
    return ""


def _inner_model(annotation: Any) -> Any:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        inner = _inner_model(arg)
        if inner is not None:
            return inner
    return None


def format_validation_error(exc: ValidationError, source: str, model: Any = None) -> str:
    """One line per problem: the dotted key, the value given, and what is allowed."""
    model = Config if model is None else model
    lines = [f"invalid configuration ({source}):"]
    for err in exc.errors():
        loc = tuple(err.get("loc", ()))
        key = ".".join(str(p) for p in loc) or "(top level)"
        msg = err.get("msg", "")
        if err.get("type") == "extra_forbidden":
            parent = loc[:-1]
            allowed = _allowed((*parent, "__none__"), model) if parent else ""
            if not parent:
                allowed = "known keys here: " + ", ".join(model.model_fields)
            lines.append(f"  key '{key}': unknown key; {allowed}")
            continue
        value = err.get("input")
        allowed = _allowed(loc, model)
        line = f"  key '{key}' = {value!r}: {msg}"
        if allowed:
            line += f" ({allowed})"
        lines.append(line)
    return "\n".join(lines)


def _validate(data: dict[str, Any], source: str) -> Config:
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None


def load_scenario(
    scenario: str | Path | Config = "paper-a",
    overrides: dict[str, Any] | None = None,
) -> Config:
    """The validated configuration of a shipped scenario name or a TOML file, with overrides.

    >>> cfg = load_scenario("paper-a", {"robots.count": 30})
    >>> cfg.robots.count
    30
    """
    if isinstance(scenario, Config):
        return scenario.replace(overrides) if overrides else scenario
    data = _raw_scenario(scenario)
    if overrides:
        data = apply_overrides(data, overrides)
    return _validate(data, source=f"scenario '{scenario}'")

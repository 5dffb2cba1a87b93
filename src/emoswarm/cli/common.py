"""Options and helpers shared by the commands."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from emoswarm.config import ConfigError, parse_value


def parse_sets(values: tuple[str, ...]) -> dict[str, Any]:
    """``--set KEY=VALUE`` pairs as a dict of dotted keys; VALUE in TOML syntax."""
    out: dict[str, Any] = {}
    for item in values:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set robots.count=30")
        out[key.strip()] = parse_value(value.strip())
    return out


def split_heuristics(text: str) -> list[str]:
    names = [h.strip() for h in text.split(",") if h.strip()]
    if not names:
        raise ConfigError(f"--heuristic {text!r}: name at least one heuristic (hl, rs, rsii)")
    return names


def set_option(f: Callable) -> Callable:
    return click.option(
        "--set",
        "sets",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override one dotted configuration key (repeatable), e.g. robots.count=30.",
    )(f)


def seed_option(f: Callable) -> Callable:
    return click.option(
        "--seed",
        type=click.IntRange(0, 2**63 - 1),
        default=0,
        show_default=True,
        help="Seed of the random stream.",
    )(f)


def check_out_dir(out: Path, names: tuple[str, ...], force: bool) -> None:
    """Refuse to overwrite existing results unless forced; refuse a file where a folder goes."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if force:
        return
    for name in names:
        if (out / name).exists():
            raise ConfigError(
                f"--out {out}: {out / name} already exists; pass --force to overwrite it"
            )


def say_if_compiling(record: bool = False) -> None:
    """On stderr, before the first run after install: the kernel compiles (some 20 s)."""
    from emoswarm.engine import kernel_is_cached

    if not kernel_is_cached(record):
        click.echo("compiling the kernel (first run only) ...", err=True)

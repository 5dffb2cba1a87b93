"""Options and helpers shared by the commands: one vocabulary, defined once.

``--runs``, ``--seed``, ``--set`` and ``--force`` mean the same in every command that has them
(``run``, ``reproduce``, ``sweep``); :func:`interruptible` says, after Ctrl-C, what a command
kept and how to resume it.
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click

from emoswarm.config import ConfigError, parse_value

#: Exit status after Ctrl-C (128 + SIGINT), as a shell reports it.
EXIT_INTERRUPTED = 130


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
        help="Override one dotted configuration key (repeatable; VALUE in TOML syntax), "
        "e.g. robots.count=30.",
    )(f)


def runs_option(
    per: str, default: int | None = 500, minimum: int = 1, unset: str = ""
) -> Callable[[Callable], Callable]:
    """``--runs/-n N``: runs 0 .. N-1 of every ``per`` (a heuristic, a cell, a point)."""
    return click.option(
        "--runs",
        "-n",
        type=click.IntRange(minimum),
        default=default,
        show_default=default is not None,
        help=f"Runs per {per}: run indices 0 .. N-1."
        + (f" [default: {unset}]" if default is None and unset else ""),
    )


def seed_option(default: int | None = 0, unset: str = "") -> Callable[[Callable], Callable]:
    """``--seed S``: a run's outcome depends only on (configuration, seed, run index)."""
    return click.option(
        "--seed",
        type=click.IntRange(0, 2**63 - 1),
        default=default,
        show_default=default is not None,
        help="Seed of the random stream; a run depends only on (configuration, seed, run "
        "index)." + (f" [default: {unset}]" if default is None and unset else ""),
    )


def force_option(f: Callable) -> Callable:
    return click.option(
        "--force",
        is_flag=True,
        help="Start --out afresh: empty a folder that an emoswarm command made (everything "
        "in it goes). A folder that emoswarm did not make is never deleted.",
    )(f)


def say_if_compiling(record: bool = False) -> None:
    """On stderr, before the first run after install: the kernel compiles (some 20 s)."""
    from emoswarm.engine import kernel_is_cached

    if not kernel_is_cached(record):
        click.echo("compiling the kernel (first run only) ...", err=True)


def _progress_default(ctx: click.Context, param: click.Parameter, value: bool | None) -> bool:
    """No flag: a progress bar only when stderr is a terminal (not in logs or CI)."""
    return sys.stderr.isatty() if value is None else value


def progress_option(f: Callable) -> Callable:
    return click.option(
        "--progress/--no-progress",
        default=None,
        callback=_progress_default,
        help="Show a progress bar [default: only when stderr is a terminal].",
    )(f)


def resume_hint() -> str:
    """The command line that resumes this one: the same words, without ``--force``."""
    words = [w for w in sys.argv[1:] if w != "--force"]
    prog = Path(sys.argv[0]).name if sys.argv else "emoswarm"
    if prog != "emoswarm" or not words:
        return "run the same command again, without --force, to resume"
    return f"run the same command again to resume: {shlex.join(['emoswarm', *words])}"


class Interrupted(Exception):
    """Ctrl-C inside :func:`interruptible`: ``kept`` says what is on disk."""

    def __init__(self, kept: str) -> None:
        super().__init__(kept)
        self.kept = kept


@contextmanager
def interruptible(describe: Callable[[], str]) -> Iterator[None]:
    """Turn Ctrl-C inside into :class:`Interrupted` carrying ``describe()``: what was kept.

    ``describe`` runs after the code inside has cleaned up, so it sees what is on disk.
    """
    try:
        yield
    except KeyboardInterrupt:
        try:
            kept = describe()
        except Exception as exc:  # the message must not turn into a traceback
            kept = f"what was kept could not be listed ({exc})"
        raise Interrupted(kept) from None


def interrupted_message(exc: BaseException) -> str:
    """The lines printed after Ctrl-C: what was kept, and how to resume."""
    if isinstance(exc, Interrupted):
        return f"emoswarm: interrupted. {exc.kept}\n{resume_hint()}"
    return "emoswarm: interrupted; nothing was written"

"""The command line: ``emoswarm COMMAND ...``. Only argument handling and printing live here.

Every command validates all of its input before it writes anything; a bad configuration,
option or path exits with status 2 and a message naming the key, the value and what is allowed.
Ctrl-C exits with status 130 and says what was kept and how to resume, without a traceback.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

import click

from emoswarm.cli.common import EXIT_INTERRUPTED, Interrupted, interrupted_message
from emoswarm.config import ConfigError, ConfigWarning


class _Group(click.Group):
    """A ConfigError anywhere below: a clean message and exit status 2; Ctrl-C: what was kept
    and exit status 130."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ConfigError as exc:
            click.echo(f"emoswarm: error: {exc}", err=True)
            sys.exit(2)
        except (KeyboardInterrupt, Interrupted) as exc:
            click.echo("", err=True)
            click.echo(interrupted_message(exc), err=True)
            sys.exit(EXIT_INTERRUPTED)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="emoswarm")
def main() -> None:
    """emoswarm: swarm-robot foraging with emotional metaheuristics (Vckay and Ghose)."""
    warnings.formatwarning = _warning_line


_FORMAT_WARNING = warnings.formatwarning


def _warning_line(message: Any, category: Any, filename: str, lineno: int, line: Any = None) -> str:
    """A configuration's warning (a release point outside the field) as one line on stderr."""
    if not issubclass(category, ConfigWarning):
        return _FORMAT_WARNING(message, category, filename, lineno, line)
    return f"emoswarm: warning: {message}\n"


def _register() -> None:
    """Add every command module's commands; each module lists its own in ``COMMANDS``."""
    from emoswarm.cli import explore, reproduce, run, sweep, tune, viewer

    for module in (run, reproduce, viewer, sweep, tune, explore):
        for command in module.COMMANDS:
            main.add_command(command)


_register()

"""The command line: ``emoswarm COMMAND ...``. Only argument handling and printing live here.

Every command validates all of its input before it writes anything; a bad configuration,
option or path exits with status 2 and a message naming the key, the value and what is allowed.
"""

from __future__ import annotations

import sys
from typing import Any

import click

from emoswarm.config import ConfigError


class _Group(click.Group):
    """Turns a ConfigError anywhere below into a clean message and exit status 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ConfigError as exc:
            click.echo(f"emoswarm: error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="emoswarm")
def main() -> None:
    """emoswarm: swarm-robot foraging with emotional metaheuristics (Vckay and Ghose)."""


def _register() -> None:
    """Add every command module's commands; each module lists its own in ``COMMANDS``."""
    from emoswarm.cli import explore, reproduce, run, sweep, viewer

    for module in (run, reproduce, viewer, sweep, explore):
        for command in module.COMMANDS:
            main.add_command(command)


_register()

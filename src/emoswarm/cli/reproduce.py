"""``emoswarm reproduce``: the paper's study, its figures, statistics and claims report."""

from __future__ import annotations

import shlex
from pathlib import Path

import click

from emoswarm.cli.common import parse_sets, say_if_compiling, seed_option, set_option
from emoswarm.study.experiment import Study


@click.command()
@click.option("--runs", "-n", type=click.IntRange(2), default=500, show_default=True,
              help="Runs per (case, heuristic) cell.")  # fmt: skip
@seed_option
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=Path("results/paper"),
    show_default=True,
    help="Folder for runs.parquet, cells/, figures/, report.md and report.html.",
)
@set_option
@click.option(
    "--sensitivity",
    is_flag=True,
    help="Also rerun the study with one open choice of the paper at a time set to an "
    "alternative, and report which readings hold which claims.",
)
@click.option("--sensitivity-runs", type=click.IntRange(2), default=200, show_default=True,
              help="Runs per cell in the sensitivity studies.")  # fmt: skip
@click.option("--force", is_flag=True, help="Replace a study with other parameters in --out.")
@click.option("--threads", type=click.IntRange(1), default=None, help="Cap on compute threads.")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar.")
def reproduce(
    runs: int,
    seed: int,
    out: Path,
    sets: tuple[str, ...],
    sensitivity: bool,
    sensitivity_runs: int,
    force: bool,
    threads: int | None,
    progress: bool,
) -> None:
    """Run paper-a and paper-b with rs, rsii and hl and write the reproduction report.

    Resumable: finished (case, heuristic) cells in --out are kept, and a study interrupted
    at any point and started again ends identical to one run straight through.
    """
    from emoswarm.study.report import claims_text, sensitivity_table
    from emoswarm.study.report import reproduce as run_reproduction

    study = Study(runs=runs, seed=seed, overrides=parse_sets(sets))
    words = ["emoswarm", "reproduce", "--runs", str(runs), "--seed", str(seed), "--out", str(out)]
    for item in sets:
        words += ["--set", item]
    if sensitivity:
        words += ["--sensitivity", "--sensitivity-runs", str(sensitivity_runs)]
    command = shlex.join(words)
    say_if_compiling()
    result = run_reproduction(
        study,
        out,
        force=force,
        progress=progress,
        threads=threads,
        sensitivity_runs=sensitivity_runs if sensitivity else None,
        command=command,
    )
    click.echo(claims_text(result.claims))
    if result.sensitivity is not None:
        click.echo("")
        click.echo(f"sensitivity ({sensitivity_runs} runs per cell):")
        click.echo(sensitivity_table(result.sensitivity).to_string(index=False))
    click.echo(f"wrote {out / 'report.md'}, {out / 'report.html'} and {out / 'runs.parquet'}")


COMMANDS = (reproduce,)

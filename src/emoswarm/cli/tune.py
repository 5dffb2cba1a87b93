"""``emoswarm tune``: learn a heuristic's thresholds with Optuna, simulations on Dask."""

from __future__ import annotations

import time
from pathlib import Path

import click

from emoswarm.cli.common import interruptible
from emoswarm.config import ConfigError
from emoswarm.tune import load_tune


@click.command()
@click.argument("tune_file", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help="Folder for study.db, trials.parquet, best.toml, heldout.parquet and the report; "
    "run again to continue the study.",
)
@click.option(
    "--trials",
    type=int,
    default=None,
    help="Trials in total (continuing a study adds only the missing ones) [default: the file's].",
)
@click.option(
    "--timeout",
    type=float,
    default=None,
    metavar="SECONDS",
    help="Wall-time budget of the search, summed over the study's calls like --trials "
    "(continuing a study uses only what is left; the trials in flight are finished) "
    "[default: the file's timeout, else none].",
)
@click.option(
    "--storage",
    metavar="URL",
    default=None,
    help="An Optuna RDB storage (SQLAlchemy URL, e.g. postgresql://user@host/db) shared by "
    "several tune processes [default: sqlite:///OUT/study.db].",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="A running Dask scheduler: tcp://HOST:PORT or a scheduler JSON file; default: a "
    "LocalCluster started here.",
)
@click.option(
    "--workers",
    type=click.IntRange(1),
    default=None,
    help="LocalCluster worker processes, one thread each [default: one per CPU core].",
)
@click.option(
    "--force",
    is_flag=True,
    help="Start --out afresh: empty a folder that an emoswarm command made (everything in it "
    "goes, study.db included), and replace a study of another tune file under the same name "
    "in --storage. A folder that emoswarm did not make is never deleted.",
)
@click.option("--heldout/--no-heldout", default=True, help="Run the held-out check at the end.")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar.")
def tune(
    tune_file: Path,
    out: Path,
    trials: int | None,
    timeout: float | None,
    storage: str | None,
    scheduler: str | None,
    workers: int | None,
    force: bool,
    heldout: bool,
    progress: bool,
) -> None:
    """Tune the heuristic of TUNE_FILE (TOML) into --out; judge it on held-out runs.

    Run the same command again to continue the study (Ctrl-C keeps its trials).
    """
    from emoswarm.tune.run import check_timeout, kept_trials, run_tune

    if scheduler is not None and workers is not None:
        raise ConfigError(
            "--workers is for the LocalCluster; with --scheduler the cluster has its own"
        )
    if trials is not None and trials < 1:
        raise ConfigError(f"--trials {trials}: must be at least 1")
    check_timeout(timeout)
    plan = load_tune(tune_file)
    click.echo(f"tune: {plan.describe()}")
    start = time.perf_counter()
    kept = interruptible(lambda: kept_trials(plan, out, storage))
    if plan.spec.environments is not None:
        from emoswarm.tune.envmap import run_environments

        with kept:
            files = run_environments(
                plan,
                out,
                trials=trials,
                timeout=timeout,
                scheduler=scheduler,
                workers=workers,
                force=force,
                progress=progress,
                echo=click.echo,
            )
        click.echo(
            f"wrote {', '.join(str(f) for f in files)} in {time.perf_counter() - start:.1f} s"
        )
        return
    with kept:
        result = run_tune(
            plan,
            out,
            trials=trials,
            timeout=timeout,
            storage=storage,
            scheduler=scheduler,
            workers=workers,
            force=force,
            progress=progress,
            heldout=heldout,
            echo=click.echo,
        )
    if (out / "report.md").is_file():
        from emoswarm.tune.report import heldout_summary

        click.echo(heldout_summary(plan, result.study, out))
    click.echo(
        f"told {result.told} trial(s) in {time.perf_counter() - start:.1f} s; wrote "
        + ", ".join(str(f) for f in result.files)
    )


COMMANDS = (tune,)

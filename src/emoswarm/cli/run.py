"""``emoswarm run``, ``scenarios``, ``heuristics`` and ``config``: simulate and inspect."""

from __future__ import annotations

import math
from importlib.metadata import version
from pathlib import Path

import click
import pandas as pd
import tomli_w

from emoswarm.cli.common import (
    check_out_dir,
    parse_sets,
    say_if_compiling,
    seed_option,
    set_option,
    split_heuristics,
)
from emoswarm.config import ConfigError, list_scenarios
from emoswarm.heuristics import ALIASES, BUILTIN, STATES
from emoswarm.simulate import resolve, simulate_result
from emoswarm.store import save_record, write_table, write_toml
from emoswarm.study.stats import summarize


def format_summary(summary: pd.DataFrame) -> str:
    """The summary table as fixed-width text."""
    head = (
        f"{'scenario':<10} {'heuristic':<10} {'runs':>5} {'mean %':>7} {'95% CI':>15} "
        f"{'median %':>9} {'>=50%':>6} {'median nu':>10} {'no invite':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in summary.itertuples():
        ci = f"[{r.removed_pct_ci_low:.1f}, {r.removed_pct_ci_high:.1f}]"
        nu = "inf" if math.isinf(r.nu_median) else f"{r.nu_median:.1f}"
        lines.append(
            f"{r.scenario:<10} {r.heuristic:<10} {r.runs:>5} {r.removed_pct_mean:>7.1f} "
            f"{ci:>15} {r.removed_pct_median:>9.1f} {r.runs_reaching_50:>6} {nu:>10} "
            f"{r.no_invite_runs:>9}"
        )
    return "\n".join(lines)


@click.command()
@click.argument("scenario")
@click.option(
    "--heuristic",
    "-H",
    default="hl",
    show_default=True,
    help="Heuristic name (hl, rs, rsii or a long name), a TOML file, or a comma list.",
)
@click.option("--runs", "-n", type=click.IntRange(1), default=500, show_default=True)
@seed_option
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder for runs.parquet, config.toml and records/; without it only the summary prints.",
)
@set_option
@click.option(
    "--record",
    type=click.IntRange(0),
    default=0,
    help="Also save the full trajectory of the first K runs (records/<heuristic>/run-R.npz).",
)
@click.option("--force", is_flag=True, help="Overwrite results already in --out.")
@click.option("--threads", type=click.IntRange(1), default=None, help="Cap on compute threads.")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar.")
def run(
    scenario: str,
    heuristic: str,
    runs: int,
    seed: int,
    out: Path | None,
    sets: tuple[str, ...],
    record: int,
    force: bool,
    threads: int | None,
    progress: bool,
) -> None:
    """Simulate RUNS runs of SCENARIO (a shipped name or a TOML file) and summarise them."""
    overrides = parse_sets(sets)
    names = split_heuristics(heuristic)
    resolved = [resolve(scenario, h, overrides) for h in names]
    if record > runs:
        raise ConfigError(f"--record {record}: at most --runs ({runs}) runs can be recorded")
    if record and out is None:
        raise ConfigError("--record needs --out: records are written to OUT/records/")
    if out is not None:
        check_out_dir(out, ("runs.parquet", "config.toml", "run.toml", "records"), force)
    say_if_compiling(record > 0)
    results = [
        simulate_result(cfg, h, runs, seed, record=record, threads=threads, progress=progress)
        for cfg, h in resolved
    ]
    table = pd.concat([r.table for r in results], ignore_index=True)
    if out is not None:
        config = resolved[0][0]
        for res in results:
            for rec in res.records:
                meta = {
                    "scenario": config.name,
                    "heuristic": res.heuristic.name,
                    "seed": seed,
                    "steps": config.steps,
                    "robots": config.robots.count,
                    "field_size": config.field.size,
                    "invite_range": config.invite.range,
                }
                save_record(
                    rec, out / "records" / res.heuristic.name / f"run-{rec.run:05d}.npz", meta
                )
        write_toml(config.to_dict(), out / "config.toml")
        write_toml(
            {
                "emoswarm": version("emoswarm"),
                "scenario": scenario,
                "seed": seed,
                "runs": runs,
                "overrides": overrides,
                "heuristics": {
                    h.name: h.model_dump(mode="json") | {"invite_states": sorted(h.invite_states)}
                    for _, h in resolved
                },
            },
            out / "run.toml",
        )
        write_table(table, out / "runs.parquet")
    click.echo(format_summary(summarize(table)))
    if out is not None:
        click.echo(f"wrote {out / 'runs.parquet'} ({len(table)} rows)")


@click.command()
def scenarios() -> None:
    """List the shipped scenarios."""
    for name, description in list_scenarios().items():
        click.echo(f"{name:<12} {description}")


@click.command()
def heuristics() -> None:
    """List the built-in heuristics and the emotional states."""
    aliases = {v: [k for k, t in ALIASES.items() if t == v] for v in BUILTIN}
    for name, h in BUILTIN.items():
        states = ", ".join(s for s in STATES if s in h.invite_states) or "none"
        click.echo(f"{name:<6} invites in: {states:<28} {h.description}")
        click.echo(f"{'':<6} aliases: {', '.join(aliases[name])}")
    click.echo("states: HL/HH = hunger low/high, LL/LH = loneliness low/high")


@click.command("config")
@click.argument("scenario")
@set_option
def show_config(scenario: str, sets: tuple[str, ...]) -> None:
    """Print the fully resolved configuration of SCENARIO as TOML."""
    cfg, _ = resolve(scenario, "hl", parse_sets(sets))
    click.echo(tomli_w.dumps(cfg.to_dict()), nl=False)


COMMANDS = (run, scenarios, heuristics, show_config)

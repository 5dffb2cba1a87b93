"""The command line: run writes its outputs; every documented error exits 2 and writes nothing."""

from __future__ import annotations

import pandas as pd
import pytest
from click.testing import CliRunner

from emoswarm.cli import main
from emoswarm.store import load_record


def invoke(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_run_writes_table_config_and_records(tmp_path):
    out = tmp_path / "a"
    res = invoke(
        "run", "paper-a", "-H", "rs,hl", "--runs", "6", "--seed", "2", "--out", str(out),
        "--set", "steps=300", "--record", "2", "--no-progress",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    table = pd.read_parquet(out / "runs.parquet")
    assert len(table) == 12 and set(table["heuristic"]) == {"rs", "hl"}
    assert "paper-a" in res.output and "mean %" in res.output
    assert "steps = 300" in (out / "config.toml").read_text()
    rec = load_record(out / "records" / "hl" / "run-00001.npz")
    assert rec.meta["heuristic"] == "hl" and rec.meta["run"] == 1 and rec.x.shape == (301, 60)
    row = table[(table.heuristic == "hl") & (table.run == 1)].iloc[0]
    assert abs(6000 - rec.prey_left[-1].sum() - row.prey_removed) < 1e-9
    # the written config is a scenario file that reproduces the run
    again = invoke("run", str(out / "config.toml"), "-H", "hl", "--runs", "6", "--seed", "2",
                   "--out", str(tmp_path / "b"), "--no-progress")  # fmt: skip
    assert again.exit_code == 0
    t2 = pd.read_parquet(tmp_path / "b" / "runs.parquet")
    hl = table[table.heuristic == "hl"].reset_index(drop=True)
    assert (t2["prey_removed"].to_numpy() == hl["prey_removed"].to_numpy()).all()


def test_same_run_resumes_another_is_refused_without_force(tmp_path):
    out = tmp_path / "a"
    args = [
        "run",
        "paper-a",
        "--runs",
        "2",
        "--set",
        "steps=20",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert invoke(*args).exit_code == 0
    before = pd.read_parquet(out / "runs.parquet")
    again = invoke(*args)  # the same command: nothing left to compute, the same table
    assert (
        again.exit_code == 0 and "resuming" in again.output and "2 of 2 runs done" in again.output
    )
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), before)
    other = CliRunner().invoke(main, [*args[:3], "3", *args[4:]])
    assert other.exit_code == 2 and "--force" in other.stderr and "runs 2 (asked 3)" in other.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), before)
    forced = invoke(*args[:3], "3", *args[4:], "--force")
    assert forced.exit_code == 0 and "resuming" not in forced.output
    assert len(pd.read_parquet(out / "runs.parquet")) == 3


ERRORS = [
    (["run", "paper-q"], "neither a shipped scenario"),
    (["run", "paper-a", "-H", "greedy"], "neither a built-in heuristic"),
    (["run", "paper-a", "--set", "robots.count=0"], "key 'robots.count' = 0"),
    (["run", "paper-a", "--set", "robots.count=many"], "key 'robots.count' = 'many'"),
    (["run", "paper-a", "--set", "robot.count=3"], "key 'robot'"),
    (["run", "paper-a", "--set", "steps"], "expected KEY=VALUE"),
    (["run", "paper-a", "--set", "directed.signal_lost=maybe"], "'live' or 'commit'"),
    (["run", "paper-a", "--set", "heuristic.boundary=middle"], "boundary"),
    (["run", "paper-a", "--runs", "0"], "--runs"),
    (["run", "paper-a", "--runs", "2", "--record", "3", "--out", "OUT"], "--record 3"),
    (["run", "paper-a", "--record", "1"], "--record needs --out"),
    (["run", "paper-a", "--seed", "-1"], "--seed"),
    (["run", "paper-a", "-H", ","], "--heuristic"),
    (["config", "paper-a", "--set", "invite.range=-1"], "invite.range"),
]


@pytest.mark.parametrize(("args", "needle"), ERRORS)
def test_errors_exit_2_and_write_nothing(tmp_path, args, needle):
    out = tmp_path / "OUT"
    args = [str(out) if a == "OUT" else a for a in args]
    if "--out" not in args and args[0] == "run":
        args = [*args, "--out", str(out)] if "--record needs" not in needle else args
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_scenario_file_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "paper-a"\n[robots]\ncount = "sixty"\n')
    res = CliRunner().invoke(main, ["run", str(bad), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "robots.count" in res.stderr
    assert not (tmp_path / "o").exists()


def test_listing_commands():
    assert "paper-a" in invoke("scenarios").output
    out = invoke("heuristics").output
    assert "hl" in out and "HL-LH" in out and "rsii" in out
    cfg = invoke("config", "paper-b", "--set", "invite.range=12").output
    assert "range = 12" in cfg and "[release]" in cfg


def test_every_command_module_registers_its_commands_by_name():
    """Each cli module's COMMANDS are on the group under their own names (a decorator that
    hid a command's name once left `explore` out and listed a 'decorator' instead)."""
    import emoswarm.cli as cli

    expected = set()
    for name in ("run", "reproduce", "viewer", "sweep", "tune", "explore"):
        module = __import__(f"emoswarm.cli.{name}", fromlist=["COMMANDS"])
        expected |= {c.name for c in module.COMMANDS}
    assert {"run", "config", "reproduce", "view", "animate", "sweep", "tune", "explore"} <= expected
    assert set(cli.main.commands) == expected
    assert "decorator" not in invoke("--help").output


def test_progress_bar_only_on_a_terminal_unless_asked(tmp_path):
    args = ["run", "paper-a", "-n", "70", "--set", "steps=20", "--set", "robots.count=5"]
    quiet = CliRunner().invoke(main, args)  # CliRunner's stderr is not a terminal
    assert quiet.exit_code == 0, quiet.output
    assert "run/s" not in quiet.stderr and "70/70" not in quiet.stderr
    loud = CliRunner().invoke(main, [*args, "--progress"])
    assert loud.exit_code == 0 and "70/70" in loud.stderr


def test_summary_columns_fit_long_names(tmp_path):
    long = tmp_path / "a-very-long-heuristic-name-indeed.toml"
    long.write_text('invite_states = ["HL-LH"]\n')
    res = CliRunner().invoke(main, ["run", "paper-a", "-H", f"{long},rs", "-n", "2",
                                    "--set", "steps=10"])  # fmt: skip
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("paper-a")]
    assert len(lines) == 2
    # the columns after the name start at the same place in every line, under the header
    head = res.output.splitlines()[0]
    col = head.index("runs")
    assert all(ln[col - 1] == " " and ln[:col].rstrip() != ln[:col] for ln in lines)
    assert len({ln.index("    2 ") for ln in lines}) == 1


@pytest.mark.parametrize("cached", [False, True])
def test_run_says_on_stderr_when_the_kernel_compiles(monkeypatch, cached):
    import emoswarm.engine

    monkeypatch.setattr(emoswarm.engine, "kernel_is_cached", lambda record=False: cached)
    res = CliRunner().invoke(
        main, ["run", "paper-a", "-n", "2", "--set", "steps=5", "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert ("compiling the kernel (first run only)" in res.stderr) == (not cached)
    assert "compiling" not in res.stdout

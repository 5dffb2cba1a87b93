"""The environment in every output, and what a resume under another environment does."""

from __future__ import annotations

import platform
import tomllib
import warnings
from importlib.metadata import version
from pathlib import Path

import pytest
import tomli_w
from click.testing import CliRunner
from distributed import Client, LocalCluster

from emoswarm.cli import main
from emoswarm.config import ConfigError
from emoswarm.provenance import (
    PACKAGES,
    EnvironmentMismatchWarning,
    VersionMismatch,
    check_resume,
    differences,
    environment,
    started_environment,
)
from emoswarm.study.experiment import Study, run_study
from emoswarm.sweep import plan_sweep, run_sweep

ASKED = ("python", "emoswarm", "numpy", "numba", "pandas", "platform")


def test_environment_names_the_versions_in_use() -> None:
    env = environment()
    assert set(ASKED) <= set(env)
    assert env["python"] == platform.python_version()
    for name in PACKAGES:
        assert env[name] == version(name), name
    assert env["machine"] == platform.machine()
    assert all(isinstance(v, str) and v for v in env.values())


def _edited(key: str, value: str) -> dict:
    return {"emoswarm": version("emoswarm"), "environment": environment() | {key: value}}


def test_same_environment_resumes_silently() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_resume({"environment": environment()}, "--out x")
    assert differences({"environment": environment()}) == {}


def test_another_emoswarm_version_refuses_and_says_why() -> None:
    with pytest.raises(VersionMismatch, match=r"--out x: was written by emoswarm 0\.0\.1"):
        check_resume(_edited("emoswarm", "0.0.1"), "--out x")
    assert issubclass(VersionMismatch, ConfigError)  # so the CLI exits with status 2


def test_a_folder_of_before_the_record_refuses_on_its_emoswarm_key_alone() -> None:
    with pytest.raises(VersionMismatch, match="0.1.0"):
        check_resume({"emoswarm": "0.1.0", "study": {}}, "--out x")
    check_resume({"emoswarm": version("emoswarm")}, "--out x")  # nothing else to compare


@pytest.mark.parametrize("key", ["numpy", "numba", "pandas", "python", "llvmlite"])
def test_other_library_versions_warn_naming_old_and_new(key: str) -> None:
    with pytest.warns(EnvironmentMismatchWarning, match=rf"{key} 0\.0\.1 -> "):
        check_resume(_edited(key, "0.0.1"), "--out x")


def test_another_kernel_release_is_recorded_but_not_compared() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_resume(_edited("platform", "Linux-1.0-x86_64"), "--out x")


def test_started_environment_keeps_the_first_unless_restarted(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    assert started_environment(path) == environment()
    old = environment() | {"numpy": "0.0.1"}
    path.write_text(tomli_w.dumps({"environment": old}), encoding="utf-8")
    assert started_environment(path) == old
    assert started_environment(path, restart=True) == environment()
    # another emoswarm version never carries over (such a folder was refused or forced)
    path.write_text(tomli_w.dumps({"environment": old | {"emoswarm": "0.0.1"}}), "utf-8")
    assert started_environment(path) == environment()


# --------------------------------------------------------------------------- in the outputs


def _toml(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def test_run_out_records_the_environment(tmp_path: Path) -> None:
    args = [
        "run",
        "paper-a",
        "-n",
        "2",
        "--set",
        "steps=30",
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert _toml(tmp_path / "run.toml")["environment"] == environment()


def _study() -> Study:
    return Study(scenarios=("paper-a",), heuristics=("hl",), runs=3, seed=1,
                 overrides={"steps": 40})  # fmt: skip


def _rewrite(path: Path, key: str, value: str) -> None:
    data = _toml(path)
    data["environment"][key] = value
    path.write_text(tomli_w.dumps(data), encoding="utf-8")


def test_study_records_warns_and_refuses(tmp_path: Path) -> None:
    run_study(_study(), tmp_path, progress=False)
    assert _toml(tmp_path / "study.toml")["environment"] == environment()
    _rewrite(tmp_path / "study.toml", "numpy", "0.0.1")
    with pytest.warns(EnvironmentMismatchWarning, match="numpy 0.0.1 ->"):
        again = run_study(_study(), tmp_path, progress=False)
    assert again.computed == ()  # the warning does not stop the resume
    assert _toml(tmp_path / "study.toml")["environment"]["numpy"] == "0.0.1"  # kept, not replaced
    _rewrite(tmp_path / "study.toml", "emoswarm", "0.0.1")
    before = (tmp_path / "study.toml").read_bytes()
    with pytest.raises(VersionMismatch, match="--force"):
        run_study(_study(), tmp_path, progress=False)
    assert (tmp_path / "study.toml").read_bytes() == before  # nothing written
    forced = run_study(_study(), tmp_path, progress=False, force=True)
    assert _toml(tmp_path / "study.toml")["environment"] == environment()
    assert forced.computed == ()  # same emoswarm in the cells: they are still valid


def test_study_cells_of_another_version_are_recomputed(tmp_path: Path, monkeypatch) -> None:
    from emoswarm.study import experiment

    run_study(_study(), tmp_path, progress=False)
    real = experiment.version
    monkeypatch.setattr(
        experiment, "version", lambda name: "9.9.9" if name == "emoswarm" else real(name)
    )
    res = run_study(_study(), tmp_path, progress=False, force=True)
    assert res.computed == (("paper-a", "hl"),)


def test_reproduce_report_names_the_environment(tmp_path: Path) -> None:
    args = ["reproduce", "-n", "20", "--set", "steps=200", "--seed", "5", "--out", str(tmp_path)]
    args.append("--no-progress")
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert _toml(tmp_path / "study.toml")["environment"] == environment()
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    env = environment()
    assert f"numpy {env['numpy']}" in report and f"numba {env['numba']}" in report
    assert f"platform {env['platform']}" in report


SWEEP = {"scenario": "paper-a", "heuristics": ["hl"], "runs": 2, "seed": 1,
         "set": {"steps": 40}, "grid": {"invite.range": [5, 30]}}  # fmt: skip


def test_sweep_records_and_warns_on_resume(tmp_path: Path) -> None:
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        run_sweep(plan_sweep(SWEEP), tmp_path, client=client, progress=False, plots=False)
        assert _toml(tmp_path / "sweep.toml")["environment"] == environment()
        _rewrite(tmp_path / "sweep.toml", "pandas", "0.0.1")
        with pytest.warns(EnvironmentMismatchWarning, match="pandas 0.0.1 ->"):
            run_sweep(plan_sweep(SWEEP), tmp_path, client=client, progress=False, plots=False)
    # another emoswarm version is a different sweep: its fingerprint holds the version
    data = _toml(tmp_path / "sweep.toml")
    data["fingerprint"], data["emoswarm"] = "0" * 64, "0.0.1"
    (tmp_path / "sweep.toml").write_text(tomli_w.dumps(data), encoding="utf-8")
    sweep_file = tmp_path.parent / f"{tmp_path.name}-sweep.toml"
    sweep_file.write_text(tomli_w.dumps(SWEEP), encoding="utf-8")
    res = CliRunner().invoke(
        main, ["sweep", str(sweep_file), "--out", str(tmp_path), "--no-progress"]
    )
    assert res.exit_code == 2
    assert "differs in: emoswarm" in res.output

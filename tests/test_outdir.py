"""Output folders: the marker, the refusals, a clean --force, the lock and writability checks."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest
from filelock import FileLock

from emoswarm.config import ConfigError
from emoswarm.outdir import (
    MARK_DIR,
    FolderInUse,
    check_file_target,
    check_writable,
    claim,
    folder_kind,
    owner_of,
)

RUN = {"scenario": "paper-a", "runs": 5, "seed": 0, "overrides": {"steps": 10}}


def test_a_fresh_folder_is_marked_first_and_the_same_identity_resumes(tmp_path: Path) -> None:
    out = tmp_path / "new" / "a"
    with claim(out, "run", RUN) as folder:
        assert not folder.resumed
        marker = tomllib.loads((out / MARK_DIR / "folder.toml").read_text())
        assert marker["kind"] == "run" and marker["identity"]["runs"] == 5
        assert [p.name for p in out.iterdir()] == [MARK_DIR]  # the marker before any result
        (out / "runs.parquet").write_text("rows")
    assert folder_kind(out) == "run" and owner_of(out / "sub" / "x.html") == (out, "run")
    with claim(out, "run", dict(RUN)) as again:
        assert again.resumed
    assert (out / "runs.parquet").read_text() == "rows"


def test_another_commands_folder_is_refused_naming_it(tmp_path: Path) -> None:
    with claim(tmp_path, "run", RUN):
        (tmp_path / "runs.parquet").write_text("rows")
        (tmp_path / "records").mkdir()
    with pytest.raises(ConfigError) as err, claim(tmp_path, "reproduce", {"runs": 5}):
        pass
    text = str(err.value)
    for needle in (str(tmp_path), "`emoswarm run`", "runs.parquet", "records/", "--force"):
        assert needle in text
    assert (tmp_path / "runs.parquet").read_text() == "rows"
    assert folder_kind(tmp_path) == "run"


def test_another_identity_is_refused_naming_what_differs(tmp_path: Path) -> None:
    with claim(tmp_path, "run", RUN):
        (tmp_path / "runs.parquet").write_text("rows")
    other = {**RUN, "seed": 3, "overrides": {"steps": 20}}
    diffs = r"seed 0 \(asked 3\); overrides.steps 10 \(asked 20\)"
    with pytest.raises(ConfigError, match=diffs), claim(tmp_path, "run", other):
        pass
    assert (tmp_path / "runs.parquet").read_text() == "rows"


@pytest.mark.parametrize("kind", ["run", "sweep"])
def test_force_empties_a_marked_folder(tmp_path: Path, kind: str) -> None:
    with claim(tmp_path, "run", RUN):
        (tmp_path / "records" / "hl").mkdir(parents=True)
        (tmp_path / "records" / "hl" / "run-00000.npz").write_text("old")
        (tmp_path / "runs.parquet").write_text("rows")
    with claim(tmp_path, kind, {**RUN, "runs": 9}, force=True) as folder:
        assert not folder.resumed
        assert [p.name for p in tmp_path.iterdir()] == [MARK_DIR]
    assert folder_kind(tmp_path) == kind


def test_force_never_deletes_a_folder_emoswarm_did_not_make(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("mine")
    (tmp_path / "data").mkdir()
    for force in (False, True):
        refused = pytest.raises(
            ConfigError, match=r"holds files .data/, thesis.tex. but no .emoswarm/ marker"
        )
        with refused, claim(tmp_path, "run", RUN, force=force):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "thesis.tex"]  # untouched


def test_a_claim_refused_inside_leaves_no_trace(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    with pytest.raises(ConfigError, match="unreachable"), claim(out, "sweep", {"runs": 1}):
        raise ConfigError("--scheduler tcp://x:1: unreachable")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_in_use_is_refused(tmp_path: Path) -> None:
    with claim(tmp_path, "sweep", {"runs": 1}):
        pass
    other = FileLock(tmp_path / MARK_DIR / "lock")  # as another process would hold it
    other.acquire()
    (tmp_path / MARK_DIR / "owner").write_text("pid 4242, emoswarm sweep, since today\n")
    try:
        in_use = pytest.raises(FolderInUse, match=r"another emoswarm process .*pid 4242")
        with in_use, claim(tmp_path, "sweep", {"runs": 1}):
            pass
        assert folder_kind(tmp_path) == "sweep"
    finally:
        other.release()
    with claim(tmp_path, "sweep", {"runs": 1}) as folder:  # free again
        assert folder.resumed


def test_unwritable_places_are_refused_before_anything_is_written(tmp_path: Path) -> None:
    afile = tmp_path / "afile.txt"
    afile.write_text("x")
    with pytest.raises(ConfigError, match="afile.txt is a file, not a folder"):
        check_writable(afile / "sub")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        check_writable(afile)
    if Path("/proc/self").is_dir():
        with pytest.raises(ConfigError, match="/proc/nope: cannot"):
            check_writable(Path("/proc/nope"))
    if os.geteuid() != 0:  # root may write anywhere that is not /proc
        locked = tmp_path / "ro"
        locked.mkdir(mode=0o500)
        with pytest.raises(ConfigError, match="cannot write"):
            check_writable(locked)
    check_writable(tmp_path / "x" / "y")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "ro") == ["afile.txt"]


def test_a_file_in_another_commands_folder_is_replaced_only_when_forced(tmp_path: Path) -> None:
    with claim(tmp_path, "reproduce", {"runs": 2}):
        (tmp_path / "figures").mkdir()
        (tmp_path / "figures" / "removed.png").write_text("figure")
    check_file_target(tmp_path / "figures" / "new.png")  # a new file may go there
    with pytest.raises(ConfigError, match=r"`emoswarm reproduce`.*--force"):
        check_file_target(tmp_path / "figures" / "removed.png")
    check_file_target(tmp_path / "figures" / "removed.png", force=True)
    (tmp_path / "afile.txt").write_text("x")
    with pytest.raises(ConfigError, match="afile.txt exists and is not a folder"):
        check_file_target(tmp_path / "afile.txt" / "x.gif")


def test_a_claim_inside_a_claim_of_the_same_folder_is_that_claim(tmp_path: Path) -> None:
    with claim(tmp_path, "reproduce", {"runs": 2}) as outer:
        (tmp_path / "cells").mkdir()
        with claim(tmp_path, "reproduce", {"runs": 2}, force=True) as inner:
            assert inner is outer and (tmp_path / "cells").is_dir()  # not emptied again
        twice = pytest.raises(FolderInUse, match="this process writes it already")
        with twice, claim(tmp_path, "sweep", {"runs": 2}):
            pass
    with claim(tmp_path, "reproduce", {"runs": 2}) as after:  # released: a claim of its own
        assert after is not outer and after.resumed

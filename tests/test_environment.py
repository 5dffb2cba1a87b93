"""The pinned environment, the citation file and the changelog agree with pyproject.toml.

``requirements.lock`` is made by ``make lock`` (uv's ``uv pip compile``); a dependency added
to or removed from ``pyproject.toml`` without ``make lock`` fails here, and so does a lock
edited by hand to a version outside a range. ``CITATION.cff`` is checked against the schema of
the Citation File Format 1.2.0 (``tests/data/cff-1.2.0.schema.json``, from the format's own
repository, citation-file-format/citation-file-format at tag 1.2.0, CC-BY-4.0).
"""

from __future__ import annotations

import json
import re
import tomllib
from importlib.metadata import PackageNotFoundError, requires, version
from pathlib import Path

import jsonschema
import yaml
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
LOCK = ROOT / "requirements.lock"
SCHEMA = Path(__file__).parent / "data" / "cff-1.2.0.schema.json"


def makefile_value(name: str) -> str:
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    found = re.search(rf"^{name}\s*:?=\s*(\S+)", text, re.MULTILINE)
    assert found, f"Makefile sets no {name}"
    return found.group(1)


def lock_entries() -> dict[str, tuple[str, list[str]]]:
    """``{canonical name: (pinned version, what the lock says it is there for)}``."""
    entries: dict[str, tuple[str, list[str]]] = {}
    current = None
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        if line.startswith(" "):  # uv's "# via" annotations under a pin
            via = line.strip().lstrip("#").strip().removeprefix("via").strip()
            if current and via:
                entries[current][1].append(via)
            continue
        req = Requirement(line.split(";")[0].strip())
        pins = [s for s in req.specifier if s.operator == "=="]
        assert len(pins) == 1 and len(req.specifier) == 1, f"{LOCK.name}: not a pin: {line!r}"
        current = canonicalize_name(req.name)
        entries[current] = (pins[0].version, [])
    return entries


def lock_target() -> dict[str, str]:
    """The marker environment the lock is resolved for (Makefile: LOCK_PYTHON, LOCK_PLATFORM)."""
    py = makefile_value("LOCK_PYTHON")
    assert makefile_value("LOCK_PLATFORM").startswith("x86_64-manylinux")
    return default_environment() | {
        "python_version": py,
        "python_full_version": f"{py}.0",
        "sys_platform": "linux",
        "platform_system": "Linux",
        "platform_machine": "x86_64",
        "os_name": "posix",
        "implementation_name": "cpython",
        "platform_python_implementation": "CPython",
    }


def project_requirements() -> list[tuple[str, Requirement]]:
    """Every requirement of pyproject.toml, with where it is listed."""
    project = PYPROJECT["project"]
    out = [("dependencies", Requirement(r)) for r in project["dependencies"]]
    for extra, reqs in project.get("optional-dependencies", {}).items():
        out += [(f"[{extra}]", Requirement(r)) for r in reqs]
    return out


def test_the_lock_pins_every_requirement_inside_its_range() -> None:
    pins = lock_entries()
    target = lock_target()
    problems = []
    for where, req in project_requirements():
        if req.marker is not None and not req.marker.evaluate(target):
            continue
        name = canonicalize_name(req.name)
        if name not in pins:
            problems.append(f"{req} ({where}) is not in {LOCK.name}")
        elif not req.specifier.contains(pins[name][0], prereleases=True):
            problems.append(f"{req} ({where}): {LOCK.name} pins {name}=={pins[name][0]}")
    assert not problems, "run `make lock`:\n" + "\n".join(problems)


def test_the_lock_pins_what_requested_extras_bring() -> None:
    """``dask[distributed]``: the extra's own requirements are pinned too."""
    pins = lock_entries()
    missing = []
    for where, req in project_requirements():
        for extra in req.extras:
            try:
                needs = requires(req.name) or []
            except PackageNotFoundError:
                missing.append(f"{req.name} is not installed: run `make install`")
                continue
            for text in needs:
                sub = Requirement(text)
                env = lock_target() | {"extra": extra}
                wanted = sub.marker is not None and "extra" in str(sub.marker)
                if wanted and sub.marker.evaluate(env) and canonicalize_name(sub.name) not in pins:
                    missing.append(f"{sub.name} (for {req}, {where})")
    assert not missing, "run `make lock`:\n" + "\n".join(missing)


def test_the_lock_has_nothing_pyproject_no_longer_asks_for() -> None:
    direct = {canonicalize_name(req.name) for _, req in project_requirements()}
    stale = [
        name
        for name, (_, via) in lock_entries().items()
        if any(v.startswith("emoswarm") for v in via) and name not in direct
    ]
    assert not stale, f"run `make lock`: {LOCK.name} still pins {stale} for emoswarm"


def test_the_lock_is_made_by_make_lock_for_a_python_the_project_supports() -> None:
    head = LOCK.read_text(encoding="utf-8").splitlines()[:3]
    assert any("uv" in line for line in head) and any("make lock" in line for line in head)
    assert PYPROJECT["project"]["requires-python"] == ">=3.11"
    assert Version(makefile_value("LOCK_PYTHON")) >= Version("3.11")


def test_installed_versions_are_the_locked_ones() -> None:
    """``make install`` installs the lock; this fails in an environment that drifted from it."""
    differ = []
    for name, (pinned, _) in lock_entries().items():
        try:
            have = version(name)
        except PackageNotFoundError:
            differ.append(f"{name}=={pinned} is not installed")
            continue
        if Version(have) != Version(pinned):
            differ.append(f"{name} {have} installed, {LOCK.name} pins {pinned}")
    assert not differ, "run `make install` (or `make lock`):\n" + "\n".join(differ)


def test_makefile_installs_from_the_lock_then_the_project_without_deps() -> None:
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"pip install .*-r \$\(LOCK\)", text)
    assert re.search(r"pip install .*--no-deps -e \.", text)
    assert "-e '.[dev]'" not in text  # the ranges would give whatever the index holds today
    assert re.search(r"^\$\(STAMP\): \$\(LOCK\) pyproject.toml", text, re.MULTILINE)
    for target in ("install", "reproduce", "test"):
        assert re.search(rf"^{target}: \$\(STAMP\)", text, re.MULTILINE), target


# --------------------------------------------------------------------------- citation


def citation() -> dict:
    data = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    return json.loads(json.dumps(data, default=str))  # YAML dates as the schema's strings


def test_citation_file_is_valid_cff_1_2() -> None:
    schema = json.loads(SCHEMA.read_text(encoding="utf-8"))
    validator = jsonschema.Draft7Validator(
        schema, format_checker=jsonschema.Draft7Validator.FORMAT_CHECKER
    )
    errors = [f"{list(e.path)}: {e.message}" for e in validator.iter_errors(citation())]
    assert not errors, "\n".join(errors)


def test_the_schema_check_catches_a_broken_citation() -> None:
    schema = json.loads(SCHEMA.read_text(encoding="utf-8"))
    broken = citation()
    del broken["authors"]
    broken["references"][0]["doi"] = "not a doi"
    assert len(list(jsonschema.Draft7Validator(schema).iter_errors(broken))) == 2


def test_citation_names_the_software_version_and_the_paper() -> None:
    cff = citation()
    assert cff["type"] == "software"
    assert cff["version"] == PYPROJECT["project"]["version"]
    assert cff["license"] == PYPROJECT["project"]["license"]["text"]
    (paper,) = [r for r in cff["references"] if "Emotional Metaheuristics" in r["title"]]
    assert paper["title"] == (
        "Emotional Metaheuristics For in-situ Foraging Using Sensor Constrained Robot Swarms"
    )
    assert [a["family-names"] for a in paper["authors"]] == ["Vckay", "Ghose"]
    assert "doi" not in paper  # the paper's source gives none: none is invented


# --------------------------------------------------------------------------- changelog

KINDS = {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security", "Results"}
RELEASE = re.compile(r"^## \[(\d+\.\d+\.\d+)\] - (\d{4}-\d{2}-\d{2})$")


def changelog_sections() -> list[tuple[str, list[str]]]:
    """``[(version or 'Unreleased', [its ### headings])]`` in file order."""
    lines = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "# Changelog"
    sections: list[tuple[str, list[str]]] = []
    for line in lines:
        if line.startswith("## "):
            if line == "## [Unreleased]":
                sections.append(("Unreleased", []))
            else:
                match = RELEASE.match(line)
                assert match, f"CHANGELOG.md: not a Keep a Changelog heading: {line!r}"
                sections.append((match.group(1), []))
        elif line.startswith("### "):
            assert sections, f"CHANGELOG.md: {line!r} before any version"
            sections[-1][1].append(line[4:].strip())
    return sections


def test_changelog_follows_keep_a_changelog() -> None:
    sections = changelog_sections()
    assert sections[0][0] == "Unreleased"
    released = [Version(v) for v, _ in sections[1:]]
    assert released, "CHANGELOG.md names no released version"
    assert released == sorted(released, reverse=True), "versions must go newest first"
    for name, kinds in sections:
        assert set(kinds) <= KINDS, f"{name}: unknown headings {set(kinds) - KINDS}"
        assert len(kinds) == len(set(kinds)), f"{name}: a heading appears twice"


def test_a_change_to_results_raises_the_version() -> None:
    """Unreleased changes to results need a version above the last release in pyproject."""
    sections = changelog_sections()
    current = Version(PYPROJECT["project"]["version"])
    last = Version(sections[1][0])
    assert current >= last
    if "Results" in sections[0][1]:
        assert current > last, (
            f"CHANGELOG.md lists changes to results under Unreleased, but pyproject.toml's "
            f"version {current} is still that of the last release {last}"
        )


def test_readme_says_how_to_cite_and_where_the_changelog_is() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "CITATION.cff" in text and "CHANGELOG.md" in text and "requirements.lock" in text

"""The live app's parts without a browser: controls from the schemas, validation by key, the
background statistics (equal to ``emoswarm.simulate`` and the study's statistics, cancelled by
newer settings), the exports, and one session driven from Python."""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
import pandas as pd
import pytest
from pydantic import BaseModel, Field

from emoswarm import load_scenario, simulate
from emoswarm.config import Config
from emoswarm.explore.compute import StatsWorker, cell_figures, compute, plan
from emoswarm.explore.controls import (
    config_controls,
    config_values,
    controls_for,
    heuristic_controls,
    heuristic_values,
    parse_text,
    validate,
)
from emoswarm.explore.export import heuristic_toml, scenario_toml
from emoswarm.heuristics import BUILTIN, STATES, Heuristic, resolve_heuristic
from emoswarm.study.stats import bootstrap_ci, count_ci

SMALL = {"steps": 200}


def _leaf_keys(data: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in data.items():
        if isinstance(v, dict):
            out |= _leaf_keys(v, f"{prefix}{k}.")
        else:
            out.add(f"{prefix}{k}")
    return out


def test_every_key_of_the_schema_is_a_control():
    config = load_scenario("paper-a")
    keys = {c.key for c in config_controls(config)}
    assert keys == _leaf_keys(config.to_dict())
    assert {c.key for c in heuristic_controls(BUILTIN["hl"])} == set(Heuristic.model_fields)


def test_controls_follow_the_types_and_ranges_of_the_schema():
    by_key = {c.key: c for c in config_controls(load_scenario("paper-a"))}
    assert by_key["directed.signal_lost"].kind == "select"
    assert by_key["directed.signal_lost"].options == ("live", "commit")
    assert by_key["prey.overlap"].kind == "bool"
    assert by_key["robots.count"].kind == "int"
    assert by_key["release.points"].kind == "text"
    h = by_key["hunger.initial"]  # ge=1, le=100: the slider spans exactly the schema's range
    assert (h.kind, h.start, h.end, h.low, h.high) == ("float", 1.0, 100.0, 1.0, 100.0)
    r = by_key["invite.range"]  # ge=0, no upper bound: a soft end beyond the value
    assert r.low == 0 and r.high is None and r.start == 0 and r.end > r.default
    size = by_key["field.size"]  # gt=0: the slider starts inside the open bound
    assert size.low_open and size.start > 0
    states = {c.key: c for c in heuristic_controls(BUILTIN["hl"])}["invite_states"]
    assert states.kind == "states" and states.options == STATES


def test_a_new_option_becomes_a_control_without_new_ui_code():
    class Extra(BaseModel):
        gain: float = Field(2.0, ge=0.5, le=8.0, description="a new option")
        mode: Literal["a", "b", "c"] = "b"

    class Model(BaseModel):
        extra: Extra = Field(default_factory=Extra)

    got = {c.key: c for c in controls_for(Model, Model())}
    assert (got["extra.gain"].kind, got["extra.gain"].start, got["extra.gain"].end) == (
        "float",
        0.5,
        8.0,
    )
    assert got["extra.gain"].description == "a new option"
    assert got["extra.mode"].options == ("a", "b", "c") and got["extra.mode"].default == "b"


def test_values_round_trip_and_text_controls_read_json_or_toml():
    config = load_scenario("paper-b", {"invite.range": 12.5})
    vals = config_values(config)
    result = validate(vals, heuristic_values(BUILTIN["rsii"]))
    assert result.ok and result.config == config and result.heuristic == BUILTIN["rsii"]
    assert parse_text('[{"count": 1, "content": 6000}]') == [{"count": 1, "content": 6000}]
    assert parse_text("[{count = 1, content = 6000.0}]") == [{"count": 1, "content": 6000.0}]
    vals["prey.patches"] = "[{count = 1, content = 6000.0}]"
    assert validate(vals, heuristic_values(BUILTIN["hl"])).config.prey_total == 6000.0


def test_refused_values_are_reported_by_key_and_nothing_is_returned():
    vals = config_values(load_scenario("paper-a"))
    hvals = heuristic_values(BUILTIN["hl"])
    vals["invite.range"] = -3.0
    vals["release.points"] = "[[0, 0], [1]]"
    hvals["hunger_threshold"] = 150.0
    result = validate(vals, hvals)
    assert not result.ok and result.config is None and result.heuristic is None
    assert "greater than or equal to 0" in result.errors["invite.range"]
    assert "point 1 = [1]" in result.errors["release.points"]
    assert "less than or equal to 100" in result.errors["heuristic.hunger_threshold"]
    # A check across keys belongs to no one control; the engine's layout check is run too.
    vals = config_values(load_scenario("paper-a"))
    vals["prey.radius"] = 30.0
    assert (
        "does not fit inside field.size"
        in validate(vals, hvals | {"hunger_threshold": 50}).errors[""]
    )
    vals = config_values(load_scenario("paper-a"))
    vals["prey.patches"] = '[{"count": 400, "content": 10}]'
    assert "cover" in validate(vals, heuristic_values(BUILTIN["hl"])).errors["prey.patches"]


def test_plan_runs_the_current_heuristic_first_and_no_builtin_twice():
    assert [h.name for h in plan(BUILTIN["hl"])] == ["hl", "rs", "rsii"]
    lonely = Heuristic(name="lonely", invite_states=frozenset({"HL-LH", "HH-LH"}))
    assert [h.name for h in plan(lonely)] == ["lonely", "rs", "rsii", "hl"]
    # An edited hl is not hl any more, whatever its name.
    assert [h.name for h in plan(BUILTIN["hl"].with_options(hunger_threshold=30))][1:] == [
        "rs",
        "rsii",
        "hl",
    ]


def test_figures_equal_simulate_and_the_study_statistics():
    config = load_scenario("paper-a", SMALL)
    snap = compute(config, BUILTIN["rsii"], 30, seed=3, chunk=7)
    assert snap.done and list(snap.cells) == ["rsii", "rs", "hl"]
    for name in ("rsii", "rs", "hl"):
        table = simulate(config, name, runs=30, seed=3)
        pd.testing.assert_frame_equal(snap.tables[name], table)
        c = snap.cells[name]
        pct = table["removed_pct"].to_numpy()
        np.testing.assert_array_equal(c.sorted_removed, np.sort(pct))
        k = int((pct >= 50).sum())
        assert c.reaching_half == k and c.reaching_half_ci == count_ci(k, 30)
        assert c.removed_mean == pytest.approx(pct.mean())
        assert c.removed_mean_ci == bootstrap_ci(pct)
        assert c.nu_median == np.median(table["nu"].to_numpy())
    assert snap.cells["rs"].no_invite_runs == 30  # random search never invites: nu infinite
    assert snap.cells["rs"].nu_median == np.inf


def test_partial_figures_say_so_and_skip_the_bootstrap():
    table = simulate("paper-a", "hl", runs=10, seed=0, steps=200)
    part = cell_figures(table, planned=40, intervals=False)
    assert not part.complete and part.runs == 10 and np.isnan(part.removed_mean_ci[0])
    assert part.reaching_half_ci == count_ci(part.reaching_half, 10)  # Wilson: cheap, kept


class _Recording(StatsWorker):
    def __init__(self, *args, **kwargs):
        self.published: list[tuple[int, int, bool]] = []
        super().__init__(*args, **kwargs)

    def _publish(self, snap):
        self.published.append(
            (snap.generation, sum(c.runs for c in snap.cells.values()), snap.done)
        )
        super()._publish(snap)


def _wait(worker, generation, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        snap = worker.latest()
        if snap is not None and snap.generation == generation and (snap.done or snap.error):
            return snap
        time.sleep(0.02)
    raise AssertionError("the worker did not finish")


def test_a_newer_change_cancels_the_older_computation():
    worker = _Recording(runs=60, chunk=5)
    try:
        slow = load_scenario("paper-a", {"steps": 600})
        first = worker.submit(slow, BUILTIN["hl"], 0)
        t0 = time.monotonic()
        while not worker.published and time.monotonic() - t0 < 120:
            time.sleep(0.005)
        newer = load_scenario("paper-a", {"steps": 100, "invite.range": 10.0})
        second = worker.submit(newer, BUILTIN["hl"], 0)
        snap = _wait(worker, second)
        assert snap.config == newer and snap.done
        pd.testing.assert_frame_equal(snap.tables["hl"], simulate(newer, "hl", runs=60, seed=0))
        older = [p for p in worker.published if p[0] == first]
        assert older and not any(done for _, _, done in older)  # stopped before it finished
        assert max(n for _, n, _ in older) < 3 * 60  # ... within a chunk of the change
        assert worker.latest().generation == second  # an older snapshot is never shown
    finally:
        worker.close()


def test_exports_are_files_emoswarm_run_reads(tmp_path):
    config = load_scenario("paper-b", {"invite.range": 17.0, "steps": 250})
    path = tmp_path / "scenario.toml"
    path.write_text(scenario_toml(config), encoding="utf-8")
    assert load_scenario(str(path)) == config
    h = Heuristic(name="lonely", invite_states=frozenset({"HH-LH", "HL-LH"}), boundary="high")
    hpath = tmp_path / "lonely.toml"
    hpath.write_text(heuristic_toml(h), encoding="utf-8")
    assert resolve_heuristic(str(hpath)) == h


def test_a_session_driven_from_python_follows_changes_and_shows_refusals():
    pytest.importorskip("panel")
    from emoswarm.explore.app import AppOptions, Explorer

    app = Explorer(AppOptions(runs=12, overrides={"steps": 150}))
    try:
        app.view()
        app.start()

        def settle():
            t0 = time.monotonic()
            while time.monotonic() - t0 < 120:
                app.poll()
                snap = app._shown
                if snap is not None and snap.done and snap.generation == app.worker.generation:
                    return snap
                time.sleep(0.02)
            raise AssertionError("no figures")

        settle()
        app.config_widgets["invite.range"].value = 8.0
        snap = settle()
        assert snap.config.invite.range == 8.0
        expected = simulate("paper-a", "hl", runs=12, seed=0, steps=150, invite__range=8.0)
        pd.testing.assert_frame_equal(snap.tables["hl"], expected)
        mean = float(expected.removed_pct.to_numpy().mean())
        assert f'data-value="{mean!r}"' in app.stats_table.object

        app.config_widgets["hunger.initial"].value = 150.0
        pane = app.error_panes["hunger.initial"]
        assert pane.visible and "less than or equal to 100" in pane.object
        assert app.config.hunger.initial == 50.0  # the last accepted settings stay
        app.config_widgets["hunger.initial"].value = 40.0
        assert not pane.visible and app.config.hunger.initial == 40.0

        # Editing a built-in's rule renames it, so its runs are never labelled hl.
        app.state_boxes["HH-LH"].value = True
        assert app.heuristic.name == "hl-edited"
        assert app.heuristic.invite_states == frozenset({"HL-LH", "HH-LH"})
        # A built-in's name on another rule is refused beside the name.
        app.heuristic_widgets["name"].value = "rs"
        assert "name of a built-in" in app.error_panes["heuristic.name"].object
        app.heuristic_widgets["name"].value = "lonely"
        assert app.heuristic.name == "lonely" and not app.error_panes["heuristic.name"].visible
        app.preset_select.value = "rsii"
        assert app.heuristic == BUILTIN["rsii"]
        assert isinstance(app.config, Config)
    finally:
        app.worker.close()


def test_the_command_refuses_a_port_in_use_and_bad_input_with_exit_status_2():
    import socket

    from click.testing import CliRunner

    from emoswarm.cli import main

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        res = CliRunner().invoke(main, ["explore", "--no-open", "--port", str(port)])
        assert res.exit_code == 2
        assert f"port {port} on 127.0.0.1 is already in use" in res.output
        assert "serving" not in res.output
    res = CliRunner().invoke(main, ["explore", "--no-open", "--set", "invite.range=-1"])
    assert res.exit_code == 2 and "invite.range" in res.output
    res = CliRunner().invoke(main, ["explore", "no-such-scenario", "--no-open"])
    assert res.exit_code == 2 and "no-such-scenario" in res.output

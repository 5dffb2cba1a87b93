"""The live app: controls from the schemas, the swarm as it runs, and 500 runs' statistics.

Built on Panel (Bokeh's server, Tornado underneath), which ships every script, style sheet and
font it serves in its own package: the page loads nothing from outside the machine. The app
only assembles views. The controls come from :mod:`emoswarm.explore.controls`, the
statistics from :class:`emoswarm.explore.compute.StatsWorker` (a background thread that has
the runs computed in a process of its own; polled here), the swarm is the replay page of :mod:`emoswarm.viewer` for the current run, shown in an
``<iframe srcdoc>`` and animated in the browser (play, pause, step, scrub, speed), and the
exports come from :mod:`emoswarm.explore.export`.

Every page served is a session of its own: its own settings, its own worker thread.
"""

from __future__ import annotations

import html
import io
import math
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import panel as pn
from bokeh.models import ColumnDataSource, Span
from bokeh.plotting import figure

from emoswarm.config import Config, ConfigError, list_scenarios, load_scenario
from emoswarm.explore.compute import COMPARED, Snapshot, StatsWorker, same_rule
from emoswarm.explore.controls import (
    Control,
    Validated,
    config_controls,
    format_text,
    heuristic_controls,
    validate,
)
from emoswarm.explore.export import (
    heuristic_toml,
    iframe,
    replay,
    replay_page,
    scenario_toml,
    table_parquet,
)
from emoswarm.heuristics import BUILTIN, STATES, Heuristic, resolve_heuristic
from emoswarm.simulate import resolve
from emoswarm.viewer import Replay
from emoswarm.viewer.style import CATEGORY_COLOURS

__all__ = ["AppOptions", "Explorer", "make_server"]

#: The swarm is animated from a recorded run; refuse to record more robot-steps than this.
MAX_RECORDED = 5_000_000
#: How often the page polls the worker and the pending swarm [ms].
POLL_MS = 100
#: Wait this long after the last change before simulating the swarm's run again [s].
SWARM_DEBOUNCE_S = 0.3
#: Line colours of the compared heuristics (the current one is drawn in black).
LINE_COLOURS = {
    "rs": CATEGORY_COLOURS["random search"],
    "rsii": CATEGORY_COLOURS["inviting"],
    "hl": CATEGORY_COLOURS["grazing"],
}
TEXT_KEYS = ("name", "description")


@dataclass(frozen=True)
class AppOptions:
    """What ``emoswarm explore`` starts the app with."""

    scenario: str = "paper-a"
    heuristic: str = "hl"
    runs: int = 500
    seed: int = 0
    run: int = 0
    overrides: dict[str, Any] = field(default_factory=dict)


def _widget(c: Control, value: Any) -> pn.widgets.Widget:
    kwargs: dict[str, Any] = {"label": c.label, "css_classes": [f"ctl-{c.css}"], "width": 300}
    if c.kind in ("float", "int"):
        lo, hi = min(c.start, float(value)), max(c.end, float(value))
        if c.kind == "int":
            cls: Any = pn.widgets.EditableIntSlider
            kwargs |= {"start": int(lo), "end": int(hi), "step": 1, "value": int(value)}
        else:
            cls = pn.widgets.EditableFloatSlider
            kwargs |= {"start": lo, "end": hi, "step": c.step, "value": float(value)}
    elif c.kind == "bool":
        cls, kwargs["value"] = pn.widgets.Checkbox, bool(value)
    elif c.kind == "select":
        cls = pn.widgets.Select
        kwargs |= {"options": list(c.options), "value": str(value)}
    else:
        cls = pn.widgets.TextInput
        kwargs["value"] = str(value) if c.key in TEXT_KEYS else format_text(value)
    if c.description and "description" in cls.param:
        kwargs["description"] = c.description  # the tooltip beside the label
    return cls(**kwargs)


def _error_html(key: str, message: str) -> str:
    return f'<div class="error" data-key="{html.escape(key)}">{html.escape(message)}</div>'


def _fmt(v: float, digits: int = 1) -> str:
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.{digits}f}"


def _ci(ci: tuple[float, float], digits: int = 1) -> str:
    lo, hi = ci
    if math.isnan(lo):
        return "CI when complete"
    return f"95 % CI {_fmt(lo, digits)} – {_fmt(hi, digits)}"


class Explorer:
    """One session of the app: the settings, their controls, the swarm and the statistics."""

    def __init__(self, options: AppOptions, pool: Executor | None = None) -> None:
        self.options = options
        self._loading = False
        self.scenarios = list(list_scenarios())
        if options.scenario not in self.scenarios:
            self.scenarios.append(options.scenario)
        self.heuristics = list(BUILTIN)
        if resolve_heuristic(options.heuristic).name not in self.heuristics:
            self.heuristics.append(options.heuristic)
        config, heuristic = resolve(options.scenario, options.heuristic, options.overrides)
        self.config: Config = config
        self.heuristic: Heuristic = heuristic
        self.worker = StatsWorker(options.runs, pool=pool)
        self._shown: Snapshot | None = None
        self._swarm_due: float | None = None
        self._swarm_generation = 0
        self._replay: Replay | None = None
        self._page = ""

        self._build_controls()
        self._build_stats()
        self._build_swarm()
        self._build_export()

    # ------------------------------------------------------------------ controls

    def _build_controls(self) -> None:
        self.scenario_select = pn.widgets.Select(
            label="scenario", options=self.scenarios, value=self.options.scenario,
            css_classes=["ctl-scenario"], width=300,
            description="a shipped scenario (or the file given); every key below starts from it",
        )  # fmt: skip
        self.preset_select = pn.widgets.Select(
            label="start from heuristic", options=self.heuristics,
            value=next(h for h in self.heuristics
                       if resolve_heuristic(h).name == self.heuristic.name),
            css_classes=["ctl-preset"], width=300,
            description="fills the heuristic's keys below from a built-in (or the file given)",
        )  # fmt: skip
        self.seed_input = pn.widgets.IntInput(
            label="seed", value=self.options.seed, start=0, css_classes=["ctl-seed"], width=140
        )
        self.run_input = pn.widgets.IntInput(
            label="run shown", value=self.options.run, start=0, css_classes=["ctl-run"], width=140
        )
        self.scenario_select.param.watch(self._scenario_changed, "value")
        self.preset_select.param.watch(self._preset_changed, "value")
        self.seed_input.param.watch(self._changed, "value")
        self.run_input.param.watch(self._run_changed, "value")

        self.config_widgets: dict[str, pn.widgets.Widget] = {}
        self.heuristic_widgets: dict[str, pn.widgets.Widget] = {}
        self.state_boxes: dict[str, pn.widgets.Checkbox] = {}
        self.error_panes: dict[str, pn.pane.HTML] = {}
        self.general_error = pn.pane.HTML("", visible=False, sizing_mode="stretch_width")

        sections: dict[str, list[Any]] = {}
        for c in heuristic_controls(self.heuristic):
            key = f"heuristic.{c.key}"
            if c.kind == "states":
                boxes = []
                for s in STATES:
                    box = pn.widgets.Checkbox(
                        label=s, value=s in c.default, css_classes=[f"ctl-state-{s}"]
                    )
                    box.param.watch(self._heuristic_edited, "value")
                    self.state_boxes[s] = box
                    boxes.append(box)
                widget: Any = pn.Column(
                    pn.pane.HTML(
                        "<small>invite in the states (HL/HH hunger low/high, LL/LH "
                        "loneliness low/high)</small>"
                    ),
                    pn.Row(*boxes[:2]),
                    pn.Row(*boxes[2:]),
                )
            else:
                widget = _widget(c, c.default)
                widget.param.watch(
                    self._changed if c.key == "name" else self._heuristic_edited, "value"
                )
                self.heuristic_widgets[c.key] = widget
            sections.setdefault("heuristic", []).append(self._with_error(key, widget))
        for c in config_controls(self.config):
            widget = _widget(c, c.default)
            widget.param.watch(self._changed, "value")
            self.config_widgets[c.key] = widget
            sections.setdefault(c.section, []).append(self._with_error(c.key, widget))

        cards = [
            pn.Card(*items, title=name, collapsed=name not in ("heuristic", "invite", "scenario"),
                    width=330, css_classes=[f"section-{name}"])
            for name, items in sections.items()
        ]  # fmt: skip
        self.controls = pn.Column(
            self.scenario_select,
            self.preset_select,
            pn.Row(self.seed_input, self.run_input),
            self.general_error,
            *cards,
            width=350,
        )

    def _with_error(self, key: str, widget: Any) -> Any:
        pane = pn.pane.HTML("", visible=False, width=300, margin=(0, 10, 8, 10))
        self.error_panes[key] = pane
        return pn.Column(widget, pane)

    def _config_values(self) -> dict[str, Any]:
        return {k: w.value for k, w in self.config_widgets.items()}

    def _heuristic_values(self) -> dict[str, Any]:
        values = {k: w.value for k, w in self.heuristic_widgets.items()}
        values["invite_states"] = [s for s in STATES if self.state_boxes[s].value]
        return values

    def _set_values(self, config: Config | None, heuristic: Heuristic | None) -> None:
        self._loading = True
        try:
            if config is not None:
                for c in config_controls(config):
                    w = self.config_widgets[c.key]
                    value = c.default
                    if c.kind == "text":
                        w.value = str(value) if c.key in TEXT_KEYS else format_text(value)
                    elif c.kind in ("float", "int"):
                        w.start = min(w.start, value)
                        w.end = max(w.end, value)
                        w.value = value
                    else:
                        w.value = value
            if heuristic is not None:
                for c in heuristic_controls(heuristic):
                    if c.kind == "states":
                        for s, box in self.state_boxes.items():
                            box.value = s in c.default
                    else:
                        self.heuristic_widgets[c.key].value = c.default
        finally:
            self._loading = False

    def _scenario_changed(self, event: Any) -> None:
        try:
            config = load_scenario(event.new)
        except ConfigError as exc:
            self._show_errors({"": str(exc)})
            return
        self._set_values(config, None)
        self._changed()

    def _preset_changed(self, event: Any) -> None:
        self._set_values(None, resolve_heuristic(event.new))
        self._changed()

    def _heuristic_edited(self, event: Any = None) -> None:
        # An edited built-in is not that built-in any more: rename it rather than mislabel
        # its runs.
        if self._loading:
            return
        name = self.heuristic_widgets["name"]
        if name.value in BUILTIN:
            vals = self._heuristic_values()
            base = BUILTIN[name.value]
            same = (
                set(vals["invite_states"]) == set(base.invite_states)
                and vals["hunger_threshold"] == base.hunger_threshold
                and vals["loneliness_threshold"] == base.loneliness_threshold
                and vals["boundary"] == base.boundary
            )
            if not same:
                self._loading = True
                try:
                    name.value = f"{name.value}-edited"
                finally:
                    self._loading = False
        self._changed()

    def _run_changed(self, event: Any = None) -> None:
        self._swarm_due = time.perf_counter()

    def _show_errors(self, errors: dict[str, str]) -> None:
        for key, pane in self.error_panes.items():
            msg = errors.get(key)
            pane.object = _error_html(key, msg) if msg else ""
            pane.visible = bool(msg)
        general = errors.get("")
        self.general_error.object = _error_html("", general) if general else ""
        self.general_error.visible = bool(general)

    def _changed(self, event: Any = None) -> None:
        """Any control moved: validate everything; start the new runs if the schemas agree."""
        if self._loading:
            return
        result = validate(self._config_values(), self._heuristic_values())
        h = result.heuristic
        if h is not None and h.name in COMPARED and not same_rule(h, BUILTIN[h.name]):
            # Its runs would be told apart from the built-in's by name alone.
            result = Validated(None, None, {"heuristic.name": (
                f"{h.name!r} is the name of a built-in heuristic with another rule; "
                "choose another name")})  # fmt: skip
        self._show_errors(result.errors)
        if not result.ok:
            self.stats_note.object = self._note_html(
                self._shown, "a refused value (see its message): the figures are those of the "
                "last settings accepted",
            )  # fmt: skip
            return
        assert result.config is not None and result.heuristic is not None
        self.config, self.heuristic = result.config, result.heuristic
        self.worker.submit(self.config, self.heuristic, int(self.seed_input.value))
        self._swarm_due = time.perf_counter() + SWARM_DEBOUNCE_S

    # ------------------------------------------------------------------ statistics

    def _build_stats(self) -> None:
        self.sources = {slot: ColumnDataSource({"rank": [], "pct": []}) for slot in
                        ("current", *COMPARED)}  # fmt: skip
        fig = figure(
            height=330, width=620, x_axis_label="run (sorted by % removed)",
            y_axis_label="% of the total prey removed", y_range=(0, 100),
            title="% removed per run, sorted (the paper's Fig. 3, read as counts of runs)",
            toolbar_location=None,
        )  # fmt: skip
        fig.add_layout(Span(location=50, dimension="width", line_dash="dashed", line_color="#888"))
        self.lines = {}
        for slot, src in self.sources.items():
            colour = "#000000" if slot == "current" else LINE_COLOURS[slot]
            self.lines[slot] = fig.line(
                "rank", "pct", source=src, line_color=colour,
                line_width=3 if slot == "current" else 2,
                line_dash="solid" if slot == "current" else "dashed", legend_label=slot,
            )  # fmt: skip
        fig.legend.location = "top_left"
        self.figure = fig
        self.stats_note = pn.pane.HTML(self._note_html(None), sizing_mode="stretch_width")
        self.stats_table = pn.pane.HTML("", sizing_mode="stretch_width")
        self.stats = pn.Column(
            pn.pane.HTML("<h2>The statistics of these settings</h2>"),
            self.stats_note,
            pn.pane.Bokeh(fig),
            self.stats_table,
        )

    def _note_html(self, snap: Snapshot | None, extra: str = "") -> str:
        planned = self.options.runs
        if snap is None:
            body = f"computing {planned} runs per heuristic…"
            attrs = 'data-done="false" data-runs="0"'
        else:
            current = snap.cells.get(snap.heuristic.name)
            n = current.runs if current else 0
            rest = ", ".join(f"{k} {c.runs}" for k, c in snap.cells.items() if k !=
                             snap.heuristic.name)  # fmt: skip
            state = "complete" if snap.done else "partial, runs still completing"
            body = (
                f"these figures rest on {n} of {planned} runs of {html.escape(snap.heuristic.name)}"
                f"{' (' + html.escape(rest) + ')' if rest else ''}, seed {snap.seed}, runs 0 to "
                f"{planned - 1}: {state}"
            )
            if snap.current_done_s is not None:
                body += f"; {snap.heuristic.name}'s {planned} runs took {snap.current_done_s:.2f} s"
            if snap.done and snap.all_done_s is not None:
                body += f", all {snap.all_done_s:.2f} s"
            if snap.error:
                body = f"the runs failed: {html.escape(snap.error)}"
            attrs = (
                f'data-done="{str(snap.done).lower()}" data-runs="{n}" '
                f'data-generation="{snap.generation}"'
                + (f' data-current-s="{snap.current_done_s:.4f}"' if snap.current_done_s else "")
            )
        if extra:
            body += f" <em>({html.escape(extra)})</em>"
        return f'<p class="stats-note" {attrs}>{body}</p>'

    def _show_snapshot(self, snap: Snapshot) -> None:
        current = snap.heuristic.name
        slots = {"current": current, **{k: k for k in COMPARED if k != current}}
        for slot, name in slots.items():
            cell = snap.cells.get(name) if name in snap.cells else None
            if slot != "current" and name == current:
                cell = None
            data = (
                {"rank": list(range(1, cell.runs + 1)), "pct": cell.sorted_removed.tolist()}
                if cell is not None else {"rank": [], "pct": []}
            )  # fmt: skip
            self.sources[slot].data = data
        self.figure.legend.items[0].label = {"value": f"{current} (current)"}
        for i, name in enumerate(COMPARED, start=1):
            # A built-in equal to the current heuristic is the black line, not run twice.
            shown = name in snap.cells and name != current
            self.figure.legend.items[i].label = {"value": name if shown else f"{name} (= current)"}
        rows = []
        for name, c in snap.cells.items():
            k_lo, k_hi = c.reaching_half_ci
            cells = [
                ("heuristic", name, html.escape(name) + (" (current)" if name == current else "")),
                ("runs", c.runs, f"{c.runs} of {c.planned}"),
                ("reaching_half", c.reaching_half,
                 f"{c.reaching_half} ({_fmt(100 * c.share_half)} %; 95 % CI "
                 f"{_fmt(100 * k_lo / c.runs)} – {_fmt(100 * k_hi / c.runs)} %)"),
                ("removed_mean", c.removed_mean,
                 f"{_fmt(c.removed_mean, 2)} ({_ci(c.removed_mean_ci)})"),
                ("nu_median", c.nu_median, f"{_fmt(c.nu_median, 0)} ({_ci(c.nu_median_ci, 0)})"),
                ("no_invite_runs", c.no_invite_runs, str(c.no_invite_runs)),
            ]  # fmt: skip
            tds = "".join(
                f'<td data-field="{f}" data-value="{html.escape(str(v))}">{text}</td>'
                for f, v, text in cells
            )
            rows.append(f'<tr data-heuristic="{html.escape(name)}">{tds}</tr>')
        self.stats_table.object = (
            '<table class="stats"><thead><tr><th>heuristic</th><th>runs</th>'
            "<th>runs reaching 50 % (share, Wilson CI)</th><th>mean % removed</th>"
            "<th>median nu (runs without invites count as ∞)</th><th>runs without invites</th>"
            f"</tr></thead><tbody>{''.join(rows)}</tbody></table>"
            "<style>table.stats{border-collapse:collapse;font-size:13px}"
            "table.stats td,table.stats th{border-bottom:1px solid #ddd;padding:3px 8px;"
            "text-align:left}</style>"
        )
        self.stats_note.object = self._note_html(snap)

    # ------------------------------------------------------------------ the swarm

    def _build_swarm(self) -> None:
        self.swarm = pn.pane.HTML("", width=640, height=1000)
        self.reset_button = pn.widgets.Button(label="Reset", css_classes=["ctl-reset"], width=90)
        self.reset_button.on_click(self._reset_swarm)
        self.swarm_note = pn.pane.HTML("", width=520)
        self.swarm_box = pn.Column(
            pn.pane.HTML("<h2>The swarm</h2>"),
            pn.Row(self.reset_button, self.swarm_note),
            self.swarm,
        )

    def _rebuild_swarm(self) -> None:
        cfg, h = self.config, self.heuristic
        run, seed = int(self.run_input.value), int(self.seed_input.value)
        size = (cfg.steps + 1) * cfg.robots.count
        if size > MAX_RECORDED:
            self.swarm.object = ""
            self._replay = None
            self.swarm_note.object = (
                f'<p class="swarm-note">run {run} is not animated: {size:,} robot-steps to '
                f"record, at most {MAX_RECORDED:,} (fewer steps or robots); the statistics "
                "still follow.</p>"
            )
            return
        self._replay = replay(cfg, h, seed, run)
        self._page = replay_page(self._replay)
        self._swarm_generation += 1
        self.swarm.object = iframe(self._page, generation=self._swarm_generation)
        self.swarm_note.object = (
            f'<p class="swarm-note">run {run} of {html.escape(h.name)}, seed {seed}: play, '
            "pause, step (arrow keys), scrub and speed are in the page below; Reset shows it "
            "again from step 0.</p>"
        )

    def _reset_swarm(self, event: Any = None) -> None:
        if self._page:
            self._swarm_generation += 1
            self.swarm.object = iframe(self._page, generation=self._swarm_generation)

    # ------------------------------------------------------------------ export

    def _build_export(self) -> None:
        def download(label: str, filename: str, make: Callable[[], Any]) -> Any:
            return pn.widgets.FileDownload(
                callback=make, filename=filename, label=label,
                css_classes=[f"export-{filename.replace('.', '-')}"], width=150,
            )  # fmt: skip

        self.exports = pn.Column(
            pn.pane.HTML(
                "<h2>Export</h2><p>the last settings accepted; the run table holds "
                "every run the figures rest on</p>"
            ),  # fmt: skip
            pn.Row(
                download(
                    "scenario TOML",
                    "scenario.toml",
                    lambda: io.BytesIO(scenario_toml(self.config).encode()),
                ),
                download(
                    "heuristic TOML",
                    "heuristic.toml",
                    lambda: io.BytesIO(heuristic_toml(self.heuristic).encode()),
                ),
                download("run table Parquet", "runs.parquet", self._export_table),
                download("replay HTML", "replay.html", self._export_replay),
            ),  # fmt: skip
        )

    def _export_table(self) -> io.BytesIO:
        snap = self._shown
        table = snap.table() if snap is not None else None
        return io.BytesIO(table_parquet(table) if table is not None and len(table) else b"")

    def _export_replay(self) -> io.BytesIO:
        if self._replay is None:
            self._rebuild_swarm()
        return io.BytesIO(self._page.encode("utf-8"))

    # ------------------------------------------------------------------ the page

    def poll(self) -> None:
        """Show the worker's newest figures; simulate the swarm's run once changes settle."""
        snap = self.worker.latest()
        if snap is not None and (snap is not self._shown):
            self._shown = snap
            self._show_snapshot(snap)
        if self._swarm_due is not None and time.perf_counter() >= self._swarm_due:
            self._swarm_due = None
            self._rebuild_swarm()

    def start(self) -> None:
        """Start the first computation and the swarm (once the page is there to show them)."""
        self.worker.submit(self.config, self.heuristic, int(self.seed_input.value))
        self._swarm_due = time.perf_counter()

    def view(self) -> pn.viewable.Viewable:
        """The page. Served, it starts computing once the browser has loaded it (a request
        that never opens the page, such as a probe of the address, costs no runs) and stops
        when the session ends; outside a server, call :meth:`start` and :meth:`poll`."""
        header = pn.pane.HTML(
            "<h1>emoswarm explore</h1><p>Every option is a control (from the configuration "
            "and heuristic schemas); each change recomputes the statistics of "
            f"{self.options.runs} runs in the background, the current heuristic first, then "
            "rs, rsii and hl on the same runs.</p>",
            sizing_mode="stretch_width",
        )
        main = pn.FlexBox(
            pn.Column(self.stats, self.exports, width=660),
            pn.Column(self.swarm_box, width=660),
            flex_wrap="wrap",
        )
        page = pn.Column(header, pn.Row(self.controls, main), sizing_mode="stretch_width")
        if pn.state.curdoc is not None and pn.state.curdoc.session_context is not None:
            pn.state.onload(self.start)
            pn.state.add_periodic_callback(self.poll, period=POLL_MS)
            pn.state.on_session_destroyed(lambda ctx: self.worker.close())
        return page


def make_server(
    options: AppOptions, port: int, host: str, show: bool, pool: Executor | None = None
) -> Any:
    """A Panel server of the app, not yet started (``server.start()``, then its io_loop).

    ``pool`` computes every session's runs (:func:`emoswarm.explore.compute.process_pool`);
    without it each session computes in its worker thread.
    """

    def session() -> pn.viewable.Viewable:
        return Explorer(options, pool).view()

    origins = [f"{host}:{port}"] + ([f"localhost:{port}"] if host == "127.0.0.1" else [])
    return pn.serve(
        {"/": session}, port=port, address=host, show=show, start=False,
        title="emoswarm explore", websocket_origin=origins, threaded=False,
        verbose=False,
    )  # fmt: skip


def scenario_path(text: str) -> str:
    """A scenario argument as given: a shipped name, or a file path made absolute."""
    return text if text in list_scenarios() else str(Path(text).resolve())

"""The statistics of the current settings, computed in the background and cancelled by newer ones.

For the current configuration and heuristic the app shows, over ``runs`` runs (500 by
default, the paper's count) of one seed: the sorted removal curve (% removed per run, sorted,
the paper's Fig. 3 read as counts of runs), the share of runs reaching 50 % with its Wilson
CI, the mean % removed with its bootstrap CI and the median nu with its bootstrap CI, all
from :mod:`emoswarm.study.stats`. The built-in ``rs``, ``rsii`` and ``hl`` follow on the
same runs (same seed and run indices, so the same prey layouts and releases), after the
current heuristic; one equal to the current heuristic is not run twice.

A :class:`StatsWorker` owns one background thread. :meth:`StatsWorker.submit` starts a new
computation and cancels the one in progress: the runs are computed in chunks, and a
computation whose generation is no longer the newest stops at the next chunk. The app has
the chunks computed in a process of its own (:func:`process_pool`): the engine's kernels
hold the GIL while they run, and the page's server must stay free to answer. Each chunk
publishes a :class:`Snapshot` (partial figures, saying how many runs they rest on), which the
app polls; nothing here touches the page. A run's row depends only on (configuration,
heuristic, seed, run index), so partial and final figures are those of ``emoswarm.simulate``
on the same runs.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from emoswarm.config import Config
from emoswarm.heuristics import BUILTIN, Heuristic
from emoswarm.simulate import simulate_result
from emoswarm.study.stats import HALF, bootstrap_ci, count_ci

__all__ = [
    "COMPARED",
    "CellFigures",
    "Snapshot",
    "StatsWorker",
    "cell_figures",
    "chunk_table",
    "compute",
    "plan",
    "process_pool",
    "same_rule",
]

#: The built-in heuristics every change is compared with, in this order.
COMPARED = ("rs", "rsii", "hl")
#: Runs per kernel call: a cancelled computation stops within one chunk.
CHUNK = 100


@dataclass(frozen=True)
class CellFigures:
    """The figures of one heuristic's runs (the first ``runs`` of ``planned``)."""

    heuristic: str
    runs: int
    planned: int
    sorted_removed: np.ndarray  # % removed per run, ascending
    reaching_half: int
    reaching_half_ci: tuple[float, float]  # Wilson, as counts of ``runs``
    removed_mean: float
    removed_mean_ci: tuple[float, float]
    nu_median: float
    nu_median_ci: tuple[float, float]
    no_invite_runs: int

    @property
    def complete(self) -> bool:
        return self.runs == self.planned

    @property
    def share_half(self) -> float:
        return self.reaching_half / self.runs if self.runs else float("nan")


def cell_figures(table: pd.DataFrame, planned: int, intervals: bool = True) -> CellFigures:
    """The figures of one heuristic's run table (mean and median CIs by percentile bootstrap).

    nu's median counts runs without an invite as infinite (MODEL.md, open point 10); its CI
    is bootstrapped only where most runs have a finite nu, as in the study's statistics.
    ``intervals=False`` leaves the bootstrap CIs out (NaN): the partial figures shown while
    runs complete skip them, as they cost more than the runs of a chunk.
    """
    pct = table["removed_pct"].to_numpy(dtype=np.float64)
    nu = table["nu"].to_numpy(dtype=np.float64)
    k = int((pct >= HALF).sum())
    finite = int(np.isfinite(nu).sum())
    nu_med = float(np.median(nu)) if nu.size else float("nan")
    nan = (float("nan"), float("nan"))
    if not intervals:
        nu_ci = mean_ci = nan
    else:
        nu_ci = bootstrap_ci(nu, np.median) if finite * 2 > nu.size else (nu_med, nu_med)
        mean_ci = bootstrap_ci(pct)
    return CellFigures(
        heuristic=str(table["heuristic"].iloc[0]) if len(table) else "",
        runs=int(pct.size),
        planned=planned,
        sorted_removed=np.sort(pct),
        reaching_half=k,
        reaching_half_ci=count_ci(k, pct.size),
        removed_mean=float(pct.mean()) if pct.size else float("nan"),
        removed_mean_ci=mean_ci,
        nu_median=nu_med,
        nu_median_ci=nu_ci,
        no_invite_runs=int(nu.size - finite),
    )


def same_rule(a: Heuristic, b: Heuristic) -> bool:
    """Whether two heuristics invite in the same states with the same thresholds."""
    keys = ("invite_states", "hunger_threshold", "loneliness_threshold", "boundary")
    return all(getattr(a, k) == getattr(b, k) for k in keys)


def plan(heuristic: Heuristic) -> list[Heuristic]:
    """The heuristics to run: the current one first, then those of :data:`COMPARED` it is not."""
    out = [heuristic]
    for name in COMPARED:
        if not same_rule(BUILTIN[name], heuristic):
            out.append(BUILTIN[name])
    return out


@dataclass
class Snapshot:
    """What is known of one computation so far; ``done`` once every heuristic is complete."""

    generation: int
    config: Config
    heuristic: Heuristic
    seed: int
    planned: int
    cells: dict[str, CellFigures] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    done: bool = False
    error: str = ""
    started: float = 0.0
    current_done_s: float | None = None  # seconds from submit to the current heuristic's figures
    all_done_s: float | None = None

    def table(self) -> pd.DataFrame:
        """Every run computed so far, all heuristics, in the run table's columns."""
        frames = [t for t in self.tables.values() if len(t)]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def compute(
    config: Config,
    heuristic: Heuristic,
    runs: int,
    seed: int,
    publish: Callable[[Snapshot], None] = lambda s: None,
    cancelled: Callable[[], bool] = lambda: False,
    generation: int = 0,
    chunk: int = CHUNK,
    started: float | None = None,
    run_chunk: Callable[[Config, Heuristic, int, int, int], pd.DataFrame] | None = None,
) -> Snapshot:
    """Compute the figures of :func:`plan`'s heuristics, publishing after every chunk.

    Returns the last snapshot: complete, or as far as it got when ``cancelled()`` turned true.
    ``started`` (``time.perf_counter()`` at the change; default now) is what the snapshot's
    timings count from. ``run_chunk(config, heuristic, first, stop, seed)`` computes the run
    table of runs ``first .. stop - 1`` (default: :func:`chunk_table` in this process).
    """
    run_chunk = chunk_table if run_chunk is None else run_chunk
    t0 = time.perf_counter() if started is None else started
    snap = Snapshot(generation, config, heuristic, seed, runs, started=t0)
    for h in plan(heuristic):
        parts: list[pd.DataFrame] = []
        for start in range(0, runs, chunk):
            if cancelled():
                return snap
            parts.append(run_chunk(config, h, start, min(runs, start + chunk), seed))
            table = pd.concat(parts, ignore_index=True)
            snap.tables[h.name] = table
            complete = len(table) == runs
            snap.cells[h.name] = cell_figures(table, runs, intervals=complete)
            if complete and h is heuristic:
                snap.current_done_s = time.perf_counter() - snap.started
            publish(snap)
    snap.all_done_s = time.perf_counter() - snap.started
    snap.done = True
    publish(snap)
    return snap


def chunk_table(config: Config, heuristic: Heuristic, first: int, stop: int, seed: int):
    """The run table of runs ``first .. stop - 1`` (what ``emoswarm.simulate`` gives for them)."""
    return simulate_result(config, heuristic, range(first, stop), seed).table


def _quiet() -> None:
    # A worker process leaves Ctrl-C to the app, which shuts it down.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _warm() -> None:
    chunk_table(Config(steps=10), BUILTIN["hl"], 0, 1, 0)


def process_pool() -> ProcessPoolExecutor:
    """A pool of one fresh process for the runs, warmed up (Numba's compiled kernels loaded).

    The engine's kernels hold the GIL while they run; in a process of their own they leave
    the app's server thread free to answer the page while 500 runs compute.
    """
    pool = ProcessPoolExecutor(
        max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=_quiet
    )
    pool.submit(_warm)
    return pool


class StatsWorker:
    """One background thread computing the newest submitted settings; older ones are cancelled.

    With ``pool`` (a :class:`concurrent.futures.Executor`, e.g. :func:`process_pool`) the
    chunks of runs are computed there, one at a time; without it, in the worker's thread.
    """

    def __init__(self, runs: int, chunk: int = CHUNK, pool: Executor | None = None) -> None:
        self.runs = runs
        self.chunk = chunk
        self.pool = pool
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._job: tuple[int, Config, Heuristic, int, float] | None = None
        self._generation = 0
        self._latest: Snapshot | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name="emoswarm-stats", daemon=True)
        self._thread.start()

    @property
    def generation(self) -> int:
        return self._generation

    def submit(self, config: Config, heuristic: Heuristic, seed: int) -> int:
        """Start computing these settings; the computation in progress stops at its next chunk."""
        with self._lock:
            self._generation += 1
            self._job = (self._generation, config, heuristic, seed, time.perf_counter())
            self._wake.notify()
            return self._generation

    def latest(self) -> Snapshot | None:
        """The newest snapshot of the newest generation, or None while it has none yet."""
        with self._lock:
            snap = self._latest
            return snap if snap is not None and snap.generation == self._generation else None

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._generation += 1
            self._wake.notify()

    def _publish(self, snap: Snapshot) -> None:
        copy = Snapshot(**{**snap.__dict__, "cells": dict(snap.cells), "tables": dict(snap.tables)})
        with self._lock:
            if snap.generation == self._generation:
                self._latest = copy

    def _run_chunk(self, config, heuristic, first, stop, seed) -> pd.DataFrame:
        if self.pool is None:
            return chunk_table(config, heuristic, first, stop, seed)
        return self.pool.submit(chunk_table, config, heuristic, first, stop, seed).result()

    def _loop(self) -> None:
        while True:
            with self._lock:
                while self._job is None and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                generation, config, heuristic, seed, started = self._job
                self._job = None
            try:
                compute(
                    config, heuristic, self.runs, seed, self._publish,
                    cancelled=lambda g=generation: g != self._generation,
                    generation=generation, chunk=self.chunk, started=started,
                    run_chunk=self._run_chunk,
                )  # fmt: skip
            except Exception as exc:  # noqa: BLE001 - shown in the page, never a dead thread
                snap = Snapshot(generation, config, heuristic, seed, self.runs, error=str(exc))
                self._publish(snap)

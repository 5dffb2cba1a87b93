"""The search: Optuna asks, Dask workers simulate, the client tells; resumable, in an RDB storage.

The client is the only process that talks to the study's storage (SQLite ``DIR/study.db`` by
default, any SQLAlchemy URL with ``storage=``): it asks Optuna for a trial, submits one task per
scenario (the trial's runs ``0 .. runs-1``, :func:`emoswarm.sweep.run.compute_chunk`) to Dask,
and tells the trial's objectives when they come back. Workers never touch the database, so
SQLite is enough on one machine and a cluster needs only the scheduler's address.

**Which trials are asked** depends only on the tune file (sampler, sampler seed, ``parallel``):
at most ``parallel`` trials are in flight and results are told in the order the trials were
asked, so trial k is always asked after exactly trials 0 .. k - parallel were told, whatever the
number of workers or the order in which tasks finish.

**Resuming.** Each trial is committed to the storage when it is asked and when it is told. A
client killed mid-search leaves its in-flight trials RUNNING; the next client fails them and
enqueues the same parameters again (Optuna's ``RetryFailedTrialCallback``), then continues to
``trials`` in total. With the folder's own storage the client holds ``DIR/.tune.lock``, so any
RUNNING trial it finds is stale; with a shared ``storage=`` URL, a trial is stale when its
heartbeat (sent every :data:`HEARTBEAT` seconds) is older than :data:`GRACE` seconds.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
import uuid
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from emoswarm.config import ConfigError
from emoswarm.store import write_table, write_toml
from emoswarm.sweep.run import _connect, _local_cluster, compute_chunk
from emoswarm.tune.objective import metrics
from emoswarm.tune.spec import TunePlan

__all__ = [
    "GRACE",
    "HEARTBEAT",
    "TuneResult",
    "make_sampler",
    "open_study",
    "prepare_out",
    "run_tune",
    "trial_values",
    "trials_table",
]

HEARTBEAT = 5  # seconds between heartbeats of a running trial (shared storages)
GRACE = 20  # a RUNNING trial without a heartbeat for this long is stale
STUDY_DB = "study.db"
TUNE_FILE = "tune.toml"
TRIALS_FILE = "trials.parquet"
LOCK_FILE = ".tune.lock"
#: Files a tune writes into DIR; --force removes them before starting afresh.
OUTPUTS = (
    STUDY_DB,
    TUNE_FILE,
    TRIALS_FILE,
    "heldout.parquet",
    "best.toml",
    "pareto",
    "report.md",
    "report.html",
    "figures",
    "environments",
    "threshold-map.toml",
)


@dataclass
class TuneResult:
    """What a call of :func:`run_tune` did."""

    out: Path
    study: Any
    told: int = 0
    resumed: bool = False
    retried: int = 0
    optuna_s: float = 0.0  # time spent asking and telling (Optuna and its storage)
    optuna_cpu_s: float = 0.0  # the same, CPU time of the client's thread
    trials: pd.DataFrame | None = None
    files: list[Path] = field(default_factory=list)


# --------------------------------------------------------------------------- storage and study


def default_storage(out: Path) -> str:
    return f"sqlite:///{(Path(out) / STUDY_DB).resolve()}"


def open_storage(url: str, heartbeat: bool = True) -> Any:
    """An Optuna RDB storage; with ``heartbeat`` its running trials send heartbeats."""
    import optuna
    from optuna.storages import RDBStorage

    # Heartbeats and their retry callback are marked experimental by Optuna; we rely on them.
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite:///") and len(url) > len("sqlite:///"):
        kwargs["engine_kwargs"] = {"creator": _sqlite_creator(url[len("sqlite:///") :])}
    if heartbeat:
        kwargs |= {"heartbeat_interval": HEARTBEAT, "grace_period": GRACE}
        kwargs["heartbeat_stale_trial_callback"] = _retry()
    for attempt in range(5):
        try:
            return RDBStorage(url, **kwargs)
        except (ImportError, ValueError, optuna.exceptions.OptunaError) as exc:
            raise ConfigError(f"--storage {url}: cannot open ({exc})") from None
        except Exception as exc:  # SQLAlchemy's errors (bad URL, no server): no common base
            # Two clients opening a new database at once race to create Optuna's tables;
            # the loser finds them made a moment later.
            if "already exists" in str(exc) and attempt < 4:
                time.sleep(0.5 * (attempt + 1))
                continue
            raise ConfigError(
                f"--storage {url}: cannot open ({type(exc).__name__}: {exc})"
            ) from None
    raise AssertionError("unreachable")


def _sqlite_creator(path: str) -> Callable[[], Any]:
    """SQLite connections in WAL mode with ``synchronous = NORMAL``.

    Every commit of a trial otherwise waits for an fsync, which made Optuna's ask and tell
    cost more than a trial's simulations. WAL with NORMAL still survives a killed process
    (SIGKILL loses no committed trial); only a power loss may drop the last commits.
    """
    import sqlite3

    def connect() -> Any:
        conn = sqlite3.connect(path, timeout=60, check_same_thread=False)
        conn.execute("pragma journal_mode = wal")
        conn.execute("pragma synchronous = normal")
        return conn

    return connect


def _retry() -> Any:
    """Optuna's callback that enqueues a stale trial's parameters again."""
    from optuna.storages import RetryHeartbeatStaleTrialCallback

    return RetryHeartbeatStaleTrialCallback(max_retry=None)


def make_sampler(plan: TunePlan, start: int = 0) -> Any:
    """The tune file's sampler; ``start`` (trials already in the study) varies its seed."""
    import optuna

    seed = int(np.random.SeedSequence([plan.spec.sampler_seed, start]).generate_state(1)[0])
    kind = plan.spec.sampler
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=plan.spec.parallel > 1)
    if kind == "nsga2":
        size = max(4, min(50, plan.spec.trials // 4))
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=size)
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.RandomSampler(seed=seed)


def open_study(plan: TunePlan, storage: Any, force: bool = False) -> Any:
    """The plan's study in ``storage`` (created if new); refuses a study of another tune file."""
    import optuna
    from optuna.trial import TrialState

    name = plan.study_name
    names = {s.study_name for s in optuna.study.get_all_study_summaries(storage)}
    if name in names:
        probe = optuna.load_study(study_name=name, storage=storage)
        stored = probe.user_attrs.get("emoswarm_fingerprint")
        for _ in range(50):  # another client may have just created it: give it time to sign
            if stored is not None:
                break
            time.sleep(0.1)
            stored = optuna.load_study(study_name=name, storage=storage).user_attrs.get(
                "emoswarm_fingerprint"
            )
        if stored != plan.fingerprint:
            if not force:
                raise ConfigError(
                    f"the storage holds a study named '{name}' of another tune file (or not "
                    "made by emoswarm); give another name or --out, or --force to replace it"
                )
            optuna.delete_study(study_name=name, storage=storage)
    done = 0
    if name in {s.study_name for s in optuna.study.get_all_study_summaries(storage)}:
        probe = optuna.load_study(study_name=name, storage=storage)
        done = len(probe.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    study = optuna.create_study(
        study_name=name,
        storage=storage,
        directions=plan.directions,
        sampler=make_sampler(plan, done),
        load_if_exists=True,
    )
    study.set_user_attr("emoswarm_fingerprint", plan.fingerprint)
    study.set_user_attr("objectives", [n for n, _ in plan.objectives])
    return study


def prepare_out(plan: TunePlan, out: Path, force: bool) -> bool:
    """Check ``out`` before anything is written; True when it holds this plan's study."""
    import tomllib

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    stored_file = out / TUNE_FILE
    if stored_file.is_file():
        try:
            stored = tomllib.loads(stored_file.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"--out {out}: cannot read {stored_file}: {exc}") from None
        if stored.get("fingerprint") == plan.fingerprint:
            return True
        if not force:
            raise ConfigError(
                f"--out {out} holds another study (its {TUNE_FILE} is of a different tune "
                "file); give another --out, or --force to replace it"
            )
        return False
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()) and not force:
        raise ConfigError(
            f"--out {out}: the folder is not empty and holds no {TUNE_FILE}; give a new or "
            "empty folder, or --force"
        )
    return False


def _clear(out: Path) -> None:
    for name in OUTPUTS:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


# --------------------------------------------------------------------------- one trial


def trial_values(plan: TunePlan, params: dict[str, Any]) -> dict[str, Any]:
    """The configuration values of an Optuna trial's parameters."""
    return {p.key: p.value(params[p.key]) for p in plan.params}


def evaluate(plan: TunePlan, values: dict[str, Any]) -> dict[str, float]:
    """A point's metrics computed in this process (the reference for the Dask path)."""
    cells = plan.cells(values)
    tables = [compute_chunk(c, h, plan.spec.seed, 0, plan.spec.runs - 1) for c, h in cells]
    return metrics([m for m, _ in plan.metrics], tables, [c for c, _ in cells])


def trials_table(study: Any, plan: TunePlan) -> pd.DataFrame:
    """Every trial of the study: number, state, parameters, metrics, duration and times."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        row: dict[str, Any] = {"trial": t.number, "state": t.state.name}
        for p in plan.params:
            v = t.params.get(p.key)
            row[p.key] = None if v is None else str(v) if p.kind == "categorical" else v
        for (name, _), v in zip(
            plan.objectives, t.values or [None] * len(plan.objectives), strict=True
        ):
            row[f"objective:{name}"] = v
        for k, v in t.user_attrs.get("metrics", {}).items():
            row[k] = float(v)
        row["duration_s"] = t.duration.total_seconds() if t.duration is not None else None
        row["started"] = t.datetime_start
        row["completed"] = t.datetime_complete
        row["client"] = t.user_attrs.get("client")
        row["retry_of"] = t.system_attrs.get("failed_trial")
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- the loop


def _recover(study: Any, exclusive: bool, echo: Callable[[str], None]) -> int:
    """Fail the stale RUNNING trials of a killed client and enqueue their parameters again."""
    from optuna.storages import fail_stale_trials
    from optuna.trial import TrialState

    before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))}
    if exclusive:
        # We hold the folder's lock: no other client uses this storage, every RUNNING is stale.
        storage = study._storage
        retry = _retry()
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            if storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL):
                retry(study, storage.get_trial(t._trial_id))
    else:
        fail_stale_trials(study)
    after = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))}
    n = len(after - before)
    if n:
        echo(f"{n} trial(s) left running by a stopped client: failed and enqueued again")
    return n


def _counted(study: Any) -> list[Any]:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))


def _best_text(study: Any, plan: TunePlan) -> str:
    from optuna.trial import TrialState

    if not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        return "-"
    if len(plan.objectives) == 1:
        return f"{study.best_value:.4g} (trial {study.best_trial.number})"
    return f"{len(study.best_trials)} on the front"


def run_tune(
    plan: TunePlan,
    out: Path | str,
    trials: int | None = None,
    storage: str | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    client: Any = None,
    force: bool = False,
    progress: bool = True,
    heldout: bool = True,
    report: bool = True,
    echo: Callable[[str], None] = print,
) -> TuneResult:
    """Continue the plan's study to ``trials`` trials in total, then the held-out check and report.

    Everything is checked (folder, storage, scheduler) before anything is written.
    """
    import optuna
    from filelock import FileLock, Timeout

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # Heartbeats are sent by this loop (ask-and-tell), not by Study.optimize: that is intended.
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed")
    out = Path(out)
    total = trials if trials is not None else plan.spec.trials
    if total < 1:
        raise ConfigError(f"--trials {total}: must be at least 1")
    resumed = prepare_out(plan, out, force)
    own_storage = storage is None
    if not own_storage:
        store = open_storage(storage)  # a bad URL exits before the folder is touched
    if scheduler is not None:
        client = _connect(scheduler)
        own_client = True
    else:
        own_client = False
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(out / LOCK_FILE))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise ConfigError(f"--out {out}: another emoswarm tune is running on it") from None
    own_cluster = None
    try:
        if force and not resumed:
            _clear(out)
        if own_storage:
            # The folder's lock makes this client the storage's only user: no heartbeats needed.
            store = open_storage(default_storage(out), heartbeat=False)
        study = open_study(plan, store, force=force)
        write_toml(plan.stored, out / TUNE_FILE)
        result = TuneResult(out, study, resumed=resumed)
        result.retried = _recover(study, own_storage, echo)
        if client is None:
            from distributed import Client

            own_cluster = _local_cluster(workers)
            client = Client(own_cluster)
            own_client = True
        result.told, result.optuna_s, result.optuna_cpu_s = _loop(
            plan, study, store, client, total, progress, echo, plan.spec.timeout
        )
        result.trials = trials_table(study, plan)
        write_table(result.trials, out / TRIALS_FILE)
        result.files.append(out / TRIALS_FILE)
        if heldout:
            from emoswarm.tune.heldout import run_heldout

            result.files += run_heldout(plan, study, out, client, echo=echo)
        if report:
            from emoswarm.tune.report import write_report

            result.files += write_report(plan, study, out)
    finally:
        if own_client and client is not None:
            client.close()
        if own_cluster is not None:
            own_cluster.close()
        lock.release()
    return result


def _loop(
    plan: TunePlan,
    study: Any,
    store: Any,
    client: Any,
    total: int,
    progress: bool,
    echo: Callable[[str], None],
    timeout: float | None,
    exclusive: bool = False,
) -> tuple[int, float, float]:
    from distributed import wait
    from optuna.trial import TrialState
    from tqdm.auto import tqdm

    dists = {p.key: p.distribution() for p in plan.params}
    spec = plan.spec
    me = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
    beat = store.get_heartbeat_interval() is not None
    inflight: deque[tuple[Any, list, list, float]] = deque()
    start = time.monotonic()
    stop = False
    told = 0
    overhead = 0.0  # seconds spent in Optuna (ask, tell, storage), for the benchmark
    overhead_cpu = 0.0  # the same as CPU time of this thread
    counted = len(_counted(study))
    best: float | None = None
    single = len(plan.objectives) == 1
    maximize = plan.directions[0] == "maximize"

    def complete() -> int:
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    with tqdm(
        total=total, initial=min(complete(), total), unit="trial", desc="tune", disable=not progress
    ) as bar:
        bar.set_postfix_str(f"best {_best_text(study, plan)}")
        while True:
            while not stop and len(inflight) < spec.parallel:
                # With the folder's own storage this client is alone: count locally, which
                # spares two reads of every trial per ask; a shared storage is asked each time.
                if (counted if exclusive else len(_counted(study))) >= total:
                    break
                o0, c0 = time.perf_counter(), time.thread_time()
                trial = study.ask(dists)
                counted += 1
                earlier = (
                    [] if exclusive else [t for t in _counted(study) if t.number < trial.number]
                )
                if len(earlier) >= total:  # another client took the last places
                    trial.set_user_attr("reason", "budget reached by another client")
                    study.tell(trial, state=TrialState.FAIL)
                    stop = True
                    break
                trial.set_user_attr("client", me)
                if beat:
                    store.record_heartbeat(trial._trial_id)
                overhead += time.perf_counter() - o0
                overhead_cpu += time.thread_time() - c0
                cells = plan.cells(trial_values(plan, trial.params))
                futures = [
                    client.submit(
                        compute_chunk,
                        c,
                        h,
                        spec.seed,
                        0,
                        spec.runs - 1,
                        key=f"emoswarm-tune-{me}-{trial.number}-{i}",
                        pure=False,
                    )
                    for i, (c, h) in enumerate(cells)
                ]
                inflight.append((trial, cells, futures, time.monotonic()))
            if not inflight:
                break
            trial, cells, futures, t0 = inflight.popleft()
            while True:
                try:
                    wait(futures, timeout=HEARTBEAT)
                    break
                except TimeoutError:
                    pass
                finally:
                    if beat:
                        for t in [trial, *(x[0] for x in inflight)]:
                            store.record_heartbeat(t._trial_id)
            tables = [f.result() for f in futures]
            for f in futures:
                f.release()
            values = metrics([m for m, _ in plan.metrics], tables, [c for c, _ in cells])
            o0, c0 = time.perf_counter(), time.thread_time()
            trial.set_user_attr("metrics", values | {"simulate_s": time.monotonic() - t0})
            study.tell(trial, [values[name] for name, _ in plan.objectives])
            overhead += time.perf_counter() - o0
            overhead_cpu += time.thread_time() - c0
            told += 1
            bar.update(1)
            if single:
                v = values[plan.objectives[0][0]]
                if best is None or (v > best if maximize else v < best):
                    best = v
                    bar.set_postfix_str(f"best {best:.4g} (trial {trial.number})")
            else:
                bar.set_postfix_str(f"told {told} this call")
            if timeout is not None and time.monotonic() - start > timeout and not stop:
                echo(f"wall-time budget of {timeout:g} s reached: finishing the trials in flight")
                stop = True
    return told, overhead, overhead_cpu

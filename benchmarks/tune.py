"""Benchmark of ``emoswarm tune``: trials per minute at 50 runs per trial, and Optuna's own cost.

Two set-ups, measured in the same call on the same tune file (paper-a, 1500 steps, 50 runs per
trial, TPE, two trials in flight, SQLite in a temporary folder):

* in-process: a Dask client with one worker thread in this process;
* a local cluster: a Dask ``LocalCluster`` with two single-thread worker processes.

Optuna's share is the time the client spends in ``ask``/``tell`` and the storage's writes,
over the wall time of the search (goal: under 5 %). Workers are warmed (Numba compiled) before
the clock starts. ``python benchmarks/tune.py [--quick]`` prints the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import tomllib
from pathlib import Path

TUNE = """
scenario = "paper-a"
heuristic = "hl"
runs = {runs}
seed = 0
trials = {trials}
parallel = 2
sampler = "tpe"
heldout_runs = 2
[set]
steps = {steps}
[space]
"heuristic.hunger_threshold" = [1.0, 100.0]
"heuristic.loneliness_threshold" = [1.0, 100.0]
"hunger.step_down" = {{ low = 0.25, high = 4.0, log = true }}
[objectives]
removed_pct_mean = "maximize"
"""


def _one(plan, client) -> dict:
    from emoswarm.tune.run import run_tune

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_tune(
            plan, Path(tmp) / "out", client=client, progress=False, heldout=False, report=False
        )
        wall = time.perf_counter() - t0
    return {
        "trials": res.told,
        "wall_s": wall,
        "trials_per_min": 60 * res.told / wall,
        "optuna_s_per_trial": res.optuna_s / res.told,
        "optuna_share": res.optuna_s / wall,
        "optuna_cpu_s_per_trial": res.optuna_cpu_s / res.told,
    }


def bench_tune(quick: bool = False) -> dict:
    """Trials per minute in-process and on a two-worker LocalCluster; Optuna's share."""
    from distributed import Client, LocalCluster

    from emoswarm.simulate import simulate
    from emoswarm.sweep.run import compute_chunk
    from emoswarm.tune import plan_tune

    trials, runs, steps = (6, 10, 300) if quick else (30, 50, 1500)
    plan = plan_tune(tomllib.loads(TUNE.format(trials=trials, runs=runs, steps=steps)))
    simulate("paper-a", "hl", runs=2, steps=50, threads=1)  # compile here
    from emoswarm.tune.run import evaluate

    point = {p.key: p.corners()[0] for p in plan.params} | {"heuristic.hunger_threshold": 50.0}
    cpu = []
    for _ in range(3):  # a trial's simulation CPU time, in this process, one thread
        c0 = time.process_time()
        evaluate(plan, point)
        cpu.append(time.process_time() - c0)
    out = {"runs_per_trial": runs, "steps": steps, "trial_cpu_s": sorted(cpu)[1]}
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0") as c:
        out["in_process"] = _one(plan, c)
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=":0",
        ) as cluster,
        Client(cluster) as c,
    ):  # fmt: skip
        config, h = plan.cells({p.key: p.corners()[0] for p in plan.params})[0]
        for w in c.scheduler_info()["workers"]:  # compile on each worker before timing
            c.submit(compute_chunk, config, h, 0, 0, 1, workers=[w], pure=False).result()
        out["cluster_2_workers"] = _one(plan, c)
    return out


def tune_section(res: dict) -> str:
    """The benchmark's lines for RESULTS.md."""
    lines = [
        "## 5. Learning thresholds (`emoswarm tune`)",
        "",
        f"{res['runs_per_trial']} runs per trial on paper-a ({res['steps']} steps), TPE, two "
        "trials in flight, SQLite storage. Optuna's share: time in ask/tell and storage over "
        "the wall time (goal under 5 %); CPU share: the client thread's CPU time in Optuna over "
        f"that plus a trial's simulation CPU time ({res['trial_cpu_s']:.2f} s, one thread).",
        "",
        "| set-up | trials | trials per minute | Optuna ms per trial (wall) | Optuna share "
        "(wall) | Optuna CPU ms per trial | Optuna CPU share |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label in (("in_process", "in-process"), ("cluster_2_workers", "LocalCluster, 2")):
        r = res[key]
        cpu = r["optuna_cpu_s_per_trial"]
        lines.append(
            f"| {label} | {r['trials']} | {r['trials_per_min']:.0f} | "
            f"{1000 * r['optuna_s_per_trial']:.1f} | {100 * r['optuna_share']:.1f} % | "
            f"{1000 * cpu:.1f} | {100 * cpu / (cpu + res['trial_cpu_s']):.1f} % |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    res = bench_tune(quick=ap.parse_args().quick)
    print(json.dumps(res, indent=1))
    print(tune_section(res))


if __name__ == "__main__":
    main()

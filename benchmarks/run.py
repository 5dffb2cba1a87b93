"""``make bench``: the benchmarks of emoswarm's engine, written to benchmarks/RESULTS.md.

1. The floor: the paper's whole study (2 scenarios x 3 heuristics x 500 runs x 60 robots x
   1500 steps) against a bare Numba random walk of the same runs, robots and steps.
2. Mesa: the same rules as a Mesa 3 model (benchmarks/mesa_model.py), ns per robot-step
   against the engine's, and a two-sample KS test of removed_pct per cell (100 runs each).
3. Scale: one field of N = 1e3 .. 1e6 robots at the paper's densities (benchmarks/scale.py),
   ns per robot-step, wall time and state memory per robot from peak RSS, each N in a fresh
   process; a log-log plot in benchmarks/scaling.png.
4. Robots with bodies (benchmarks/bodies.py): ns per robot-step against the point model at
   60 robots, one swarm of 1e3 .. 1e5 bodies, and the chipmunk path with its KS cross-check.
6. The live app (benchmarks/explore.py): change to figures for 500 runs, swarm frame rate.

Every figure is measured in this run; times are medians of ``--repeats`` (the floor and the
study interleaved), and the figures that matter are ratios. ``--quick`` shrinks everything
(for a smoke test; its figures are not the benchmark's).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numba  # noqa: E402
from scipy.stats import ks_2samp  # noqa: E402

from emoswarm.config import load_scenario  # noqa: E402
from emoswarm.engine import run_batch  # noqa: E402
from emoswarm.heuristics import BUILTIN  # noqa: E402

SCENARIOS = ("paper-a", "paper-b")
HEURISTICS = ("rs", "rsii", "hl")
SEED = 20261214


# --------------------------------------------------------------------------- 1. the floor


def study(runs: int) -> float:
    """Wall seconds of the whole study at ``runs`` runs per cell."""
    configs = [load_scenario(s) for s in SCENARIOS]
    t0 = time.perf_counter()
    for config in configs:
        for h in HEURISTICS:
            run_batch(config, BUILTIN[h], runs, seed=SEED)
    return time.perf_counter() - t0


def bench_floor(runs: int, repeats: int) -> dict:
    from floor import random_walk32, random_walk64

    config = load_scenario("paper-a")
    robots, steps, l = config.robots.count, config.steps, config.robots.step_length
    cells = len(SCENARIOS) * len(HEURISTICS)
    random_walk64(2, robots, 10, l, 0)  # compile (or load from cache) outside the timing
    random_walk32(2, robots, 10, l, 0)
    study(2)
    t64, t32, te = [], [], []
    for rep in range(repeats):
        t0 = time.perf_counter()
        random_walk64(cells * runs, robots, steps, l, rep)
        t1 = time.perf_counter()
        random_walk32(cells * runs, robots, steps, l, rep)
        t2 = time.perf_counter()
        t64.append(t1 - t0)
        t32.append(t2 - t1)
        te.append(study(runs))
    robot_steps = cells * runs * robots * steps
    out = {
        "runs_per_cell": runs,
        "robot_steps": robot_steps,
        "floor64_s": float(np.median(t64)),
        "floor32_s": float(np.median(t32)),
        "engine_s": float(np.median(te)),
        "all": {"floor64": t64, "floor32": t32, "engine": te},
    }
    out["ratio64"] = out["engine_s"] / out["floor64_s"]
    out["ratio32"] = out["engine_s"] / out["floor32_s"]
    for k in ("floor64", "floor32", "engine"):
        out[f"{k}_ns"] = out[f"{k}_s"] / robot_steps * 1e9
    return out


# --------------------------------------------------------------------------- 2. Mesa


def _mesa_cell(args: tuple[str, str, int, int, int]) -> tuple[list[float], float, int]:
    from mesa_model import run_mesa

    scenario, h, runs, steps, seed = args
    config = load_scenario(scenario, {"steps": steps})
    t0 = time.process_time()
    pct = [run_mesa(config, BUILTIN[h], seed + r)["removed_pct"] for r in range(runs)]
    return pct, time.process_time() - t0, runs * config.robots.count * steps


def bench_mesa(runs: int, steps: int, workers: int) -> dict:
    jobs = [(s, h, runs, steps, SEED) for s in SCENARIOS for h in HEURISTICS]
    with ProcessPoolExecutor(workers) as pool:
        results = list(pool.map(_mesa_cell, jobs))
    cells, mesa_cpu, mesa_steps = [], 0.0, 0
    engine_cpu, engine_steps = 0.0, 0
    numba.set_num_threads(1)  # per core, as Mesa runs
    try:
        for (scenario, h, *_), (pct, cpu, n) in zip(jobs, results, strict=True):
            config = load_scenario(scenario, {"steps": steps})
            run_batch(config, BUILTIN[h], 1)
            t0 = time.process_time()
            r = run_batch(config, BUILTIN[h], runs, seed=SEED)
            engine_cpu += time.process_time() - t0
            engine_steps += runs * config.robots.count * steps
            eng = 100.0 * r.prey_removed / r.prey_total
            ks = ks_2samp(pct, eng)
            cells.append(
                {
                    "cell": f"{scenario}/{h}",
                    "mesa_median": float(np.median(pct)),
                    "engine_median": float(np.median(eng)),
                    "ks": float(ks.statistic),
                    "p": float(ks.pvalue),
                }
            )
            mesa_cpu += cpu
            mesa_steps += n
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    mesa_ns = mesa_cpu / mesa_steps * 1e9
    engine_ns = engine_cpu / engine_steps * 1e9
    return {
        "runs_per_cell": runs,
        "steps": steps,
        "cells": cells,
        "mesa_ns": mesa_ns,
        "engine_ns": engine_ns,
        "speedup": mesa_ns / engine_ns,
    }


# --------------------------------------------------------------------------- 3. scale


def scale_one(n: int, steps: int, heuristic: str, threads: int) -> dict:
    """One N in this (fresh) process: compile small first, then time one run of N robots."""
    from emoswarm.engine import kernel, make_params
    from emoswarm.engine.rng import run_key
    from scale import scaled_config

    run_batch(scaled_config(1000, steps=5), BUILTIN[heuristic], 1, threads=threads)
    config = scaled_config(n, steps=steps)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    r = run_batch(config, BUILTIN[heuristic], 1, seed=SEED, threads=threads)
    wall = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    state = kernel.initial_state(make_params(config, BUILTIN[heuristic]), run_key(SEED, 0))
    return {
        "threads": threads,
        "state_bytes_per_robot": sum(a.nbytes for a in state) / n,
        "n": n,
        "field": config.field.size,
        "patches": config.patch_count,
        "prey_per_robot": config.prey_total / n,
        "wall_s": wall,
        "ns": wall / (n * steps) * 1e9,
        "bytes_per_robot": (rss1 - rss0) / n,
        "peak_rss_mb": rss1 / 2**20,
        "removed_pct": float(100.0 * r.prey_removed[0] / r.prey_total),
    }


def bench_scale(sizes: list[int], steps: int, heuristic: str, threads: int) -> list[dict]:
    rows = []
    for n in sizes:
        cmd = [sys.executable, __file__, "--scale-one", str(n), "--steps", str(steps)]
        cmd += ["--heuristic", heuristic, "--threads", str(threads)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(f"  N = {n:>9,}: {rows[-1]['ns']:.1f} ns/robot-step", flush=True)
    return rows


def plot_scale(rows: list[dict], path: Path) -> None:
    n = [r["n"] for r in rows]
    ns = [r["ns"] for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
    ax.loglog(n, ns, "o-", label="emoswarm, one swarm")
    ax.loglog(n, [2 * ns[0]] * len(n), ":", color="grey", label="2 x the cost at N = 1e3")
    ax.set_ylim(min(ns) / 3, max(ns) * 3)
    ax.set_xlabel("robots N in one field (paper densities)")
    ax.set_ylabel("ns per robot-step (wall)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# --------------------------------------------------------------------------- report


def machine() -> dict:
    import mesa

    return {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "numba_threads": numba.config.NUMBA_NUM_THREADS,
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "mesa": mesa.__version__,
    }


def report(m: dict, floor: dict, mesa: dict, scale: list[dict], quick: bool) -> str:
    lines = ["# Benchmarks", ""]
    if quick:
        lines += ["**--quick run: reduced sizes, not the benchmark's figures.**", ""]
    lines += [
        f"Measured {m['date']} by `make bench` (`.venv/bin/python benchmarks/run.py`) on "
        f"{m['cpus']} CPUs ({m['machine']}), {m['numba_threads']} Numba threads, load average "
        f"at the start {m['load_average'][0]:.1f}; Python {m['python']}, NumPy {m['numpy']}, "
        f"Numba {m['numba']}, Mesa {m['mesa']}. Medians of the repeats; ratios are what count.",
        "",
        "## 1. The paper's study against the random-walk floor",
        "",
        f"{len(SCENARIOS)} scenarios x {len(HEURISTICS)} heuristics x {floor['runs_per_cell']} "
        f"runs x 60 robots x 1500 steps = {floor['robot_steps']:.3g} robot-steps, parallel over "
        "runs. The floor (benchmarks/floor.py) only walks: one xorshift64* draw, a libm cosine "
        "and sine and a position update per robot per step.",
        "",
        "| kernel | wall s (median) | ns per robot-step | engine / this |",
        "|---|---|---|---|",
        f"| floor, float64 (the engine's precision) | {floor['floor64_s']:.2f} | "
        f"{floor['floor64_ns']:.1f} | **{floor['ratio64']:.2f}** |",
        f"| floor, float32 | {floor['floor32_s']:.2f} | {floor['floor32_ns']:.1f} | "
        f"{floor['ratio32']:.2f} |",
        f"| emoswarm study | {floor['engine_s']:.2f} | {floor['engine_ns']:.1f} | 1 |",
        "",
        f"Goal: engine / floor at most 1.5; measured {floor['ratio64']:.2f} against the float64 "
        f"floor. All repeats (s): {json.dumps(floor['all'])}.",
        "",
        "## 2. Against the same rules written in Mesa 3",
        "",
        f"benchmarks/mesa_model.py, {mesa['runs_per_cell']} runs per cell of {mesa['steps']} "
        "steps, one run per core; the engine on one thread for the same runs (CPU time).",
        "",
        "| | ns per robot-step (one core) |",
        "|---|---|",
        f"| Mesa 3 | {mesa['mesa_ns']:.0f} |",
        f"| emoswarm | {mesa['engine_ns']:.1f} |",
        f"| **Mesa / emoswarm** | **{mesa['speedup']:.0f}x** (goal 1000x) |",
        "",
        "Independent implementations: removed_pct per cell, two-sample Kolmogorov-Smirnov "
        "(scipy.stats.ks_2samp); the same distribution is not rejected where p > 0.01.",
        "",
        "| cell | Mesa median % | engine median % | KS D | p | agree |",
        "|---|---|---|---|---|---|",
    ]
    for c in mesa["cells"]:
        lines.append(
            f"| {c['cell']} | {c['mesa_median']:.1f} | {c['engine_median']:.1f} | "
            f"{c['ks']:.3f} | {c['p']:.3f} | {'yes' if c['p'] > 0.01 else 'NO'} |"
        )
    first = scale[0]["ns"]
    lines += [
        "",
        "## 3. One swarm of N robots",
        "",
        "Case A grown to N robots at the paper's densities (benchmarks/scale.py: 26.7 area "
        "units and 100 prey per robot, groups of 30 released at random points), hunger-"
        f"loneliness, 1500 steps, one run on {scale[0]['threads']} thread(s), each N in a fresh "
        "process. Memory: the growth of peak RSS during the run / N (0 where the run stays "
        "under the peak that compiling left), and the bytes of the run's State arrays / N.",
        "",
        "| N | field edge | patches | wall s | ns per robot-step | / N=1e3 | peak RSS growth "
        "B/robot | State B/robot | peak RSS MB | removed % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in scale:
        lines.append(
            f"| {r['n']:,} | {r['field']:.0f} | {r['patches']:,} | {r['wall_s']:.1f} | "
            f"{r['ns']:.1f} | {r['ns'] / first:.2f} | {r['bytes_per_robot']:.0f} | "
            f"{r['state_bytes_per_robot']:.0f} | {r['peak_rss_mb']:.0f} | "
            f"{r['removed_pct']:.1f} |"
        )
    lines += [
        "",
        "Goals: ns per robot-step within 2x from 1e3 to 1e6; 1e6 robots x 1500 steps under "
        "60 s; under 100 bytes per robot. Plot: `benchmarks/scaling.png`.",
        "",
        *WHERE_THE_TIME_GOES,
    ]
    return "\n".join(lines)


# Not measured by this script: from perf and gdb samples of long runs on one thread (Dec 2026).
WHERE_THE_TIME_GOES = [
    "## Where the remaining time goes",
    "",
    "Profiled with perf on one thread (not re-measured by this script). For the paper's 60 "
    "robots most of the time is libm's sincos for the random-walk headings, the floor's own "
    "cost, and the stages' loops over the robots. A fixed cost per step remains, about 210 ns "
    "per step per core (a one-robot swarm that never finds prey), down from about 1000 ns: "
    "it was Numba's atomic reference counting (NRT_incref / NRT_decref, found by matching "
    "perf's hot addresses to those functions), which the stages now avoid by taking their "
    "arrays as arguments and compiling as functions of their own; the graze stage keeps some "
    "12 reference pairs per step. For one swarm of 1e6 robots the State (86 B per robot) no "
    "longer fits in cache and each stage streams it, which is where the rise in ns per "
    "robot-step with N comes from. The Mesa goal (1000x) is out of reach of any kernel that "
    "draws a heading with libm: the float64 floor itself is only about 100 times faster per "
    "core than the Mesa model. The parallel step for one big swarm (kernel.swarm_step, used "
    "from 200 000 robots when a batch has fewer runs than threads) gains little on a shared "
    "machine (three barriers per step), so the scale table is measured on one thread.",
    "",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, a smoke test")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    ap.add_argument("--scale-one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=1500, help=argparse.SUPPRESS)
    ap.add_argument("--heuristic", default="hl", help=argparse.SUPPRESS)
    ap.add_argument(
        "--scale-threads",
        type=int,
        default=1,
        help="threads for the one-swarm runs (default 1: the per-core cost; see RESULTS.md)",
    )
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scale_one:
        print(json.dumps(scale_one(args.scale_one, args.steps, args.heuristic, args.threads)))
        return
    q = args.quick
    m = machine()
    print(json.dumps(m), flush=True)
    print("1. floor ...", flush=True)
    floor = bench_floor(runs=20 if q else 500, repeats=1 if q else args.repeats)
    print(f"  engine / floor64 = {floor['ratio64']:.2f}", flush=True)
    print("2. mesa ...", flush=True)
    mesa = bench_mesa(runs=10 if q else 100, steps=300 if q else 1500, workers=os.cpu_count() or 1)
    print(f"  Mesa / engine per robot-step = {mesa['speedup']:.0f}", flush=True)
    print("3. scale ...", flush=True)
    sizes = [1000, 10_000] if q else [1000, 10_000, 100_000, 1_000_000]
    scale = bench_scale(sizes, 300 if q else 1500, "hl", args.scale_threads)
    plot_scale(scale, HERE / "scaling.png")
    text = report(m, floor, mesa, scale, q)
    print("4. tune ...", flush=True)  # benchmarks/tune.py: trials per minute, Optuna's share
    from tune import bench_tune, tune_section

    text += "\n" + tune_section(bench_tune(quick=q))

    # Robots with bodies (benchmarks/bodies.py).
    from bodies import bench_bodies, report_lines

    print("5. bodies ...", flush=True)
    text += "\n\n" + "\n".join(report_lines(bench_bodies(q, args.repeats)))

    print("6. explore ...", flush=True)
    import explore  # benchmarks/explore.py: the live app's change-to-figures time and frame rate

    app = explore.bench(quick=q, repeats=1 if q else args.repeats)
    text += "\n" + "\n".join(explore.report(app))
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()

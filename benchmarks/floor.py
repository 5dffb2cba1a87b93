"""The floor: the fastest Numba random walk for the same runs, robots and steps as a study.

Each robot takes a random heading and a step of length l, every step, nothing else. The draws
are the engine's own hash family (emoswarm.engine.rng: one SplitMix64 finaliser per robot-step
on a per-step key, counter based), so the floor pays for the same random bits as the engine.
The heading's cosine and sine come from libm; ``random_walk32`` is float32 throughout
(positions, angle, cosf/sinf), the fair floor that the engine is measured against;
``random_walk64`` is float64 throughout (positions, angle, cos/sin), what the engine did before
it drew headings as polynomials of the hash bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, uint64

from emoswarm.engine.rng import STREAM_HEADING, bits, run_key, step_key

_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53
_S11 = np.uint64(11)
_S40 = np.uint64(40)


@njit(parallel=True, cache=True)
def random_walk64(runs: int, robots: int, steps: int, l: float, seed: int) -> np.ndarray:
    """Final mean position (x + y) of each run, so that no work can be optimised away."""
    out = np.empty(runs)
    two_pi = 2.0 * np.pi * _TO_UNIT
    for r in prange(runs):
        x = np.zeros(robots)
        y = np.zeros(robots)
        key = run_key(seed, r)
        for t in range(steps):
            hk = step_key(key, uint64(t))
            for i in range(robots):
                h = two_pi * float(bits(hk, i, STREAM_HEADING) >> _S11)
                x[i] += l * np.cos(h)
                y[i] += l * np.sin(h)
        out[r] = (x.sum() + y.sum()) / robots
    return out


@njit(parallel=True, cache=True)
def random_walk32(runs: int, robots: int, steps: int, l: float, seed: int) -> np.ndarray:
    """As :func:`random_walk64` in float32 (positions, a 24-bit angle, cosf/sinf)."""
    out = np.empty(runs)
    two_pi = np.float32(2.0 * np.pi / 16777216.0)  # 2 pi * 2**-24
    lf = np.float32(l)
    for r in prange(runs):
        x = np.zeros(robots, np.float32)
        y = np.zeros(robots, np.float32)
        key = run_key(seed, r)
        for t in range(steps):
            hk = step_key(key, uint64(t))
            for i in range(robots):
                h = two_pi * np.float32(bits(hk, i, STREAM_HEADING) >> _S40)
                x[i] += lf * np.cos(h)
                y[i] += lf * np.sin(h)
        out[r] = (x.sum() + y.sum()) / robots
    return out

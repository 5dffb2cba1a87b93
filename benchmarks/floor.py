"""The floor: the fastest Numba random walk for the same runs, robots and steps as a study.

Each robot takes a random heading and a step of length l, every step, nothing else. The random
stream is xorshift64* (Vigna 2016), one multiply per draw, one sequential generator per run:
picked for speed, not to match the engine's counter-based stream. The heading's cosine and
sine come from libm, as in the engine; ``precision`` picks float64 or float32 arithmetic.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, uint64

_M = np.uint64(0x2545F4914F6CDD1D)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S12 = np.uint64(12)
_S25 = np.uint64(25)
_S27 = np.uint64(27)
_S11 = np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@njit(parallel=True, cache=True)
def random_walk64(runs: int, robots: int, steps: int, l: float, seed: int) -> np.ndarray:
    """Final mean position (x + y) of each run, so that no work can be optimised away."""
    out = np.empty(runs)
    two_pi = 2.0 * np.pi
    for r in prange(runs):
        x = np.zeros(robots)
        y = np.zeros(robots)
        z = (uint64(seed) + uint64(r) + uint64(1)) * _GOLDEN
        for _t in range(steps):
            for i in range(robots):
                z ^= z >> _S12
                z ^= z << _S25
                z ^= z >> _S27
                h = two_pi * (float((z * _M) >> _S11) * _TO_UNIT)
                x[i] += l * np.cos(h)
                y[i] += l * np.sin(h)
        out[r] = (x.sum() + y.sum()) / robots
    return out


@njit(parallel=True, cache=True)
def random_walk32(runs: int, robots: int, steps: int, l: float, seed: int) -> np.ndarray:
    """As :func:`random_walk64` in float32 (positions, heading, cosf/sinf)."""
    out = np.empty(runs)
    two_pi = np.float32(2.0 * np.pi / 9007199254740992.0)
    lf = np.float32(l)
    for r in prange(runs):
        x = np.zeros(robots, np.float32)
        y = np.zeros(robots, np.float32)
        z = (uint64(seed) + uint64(r) + uint64(1)) * _GOLDEN
        for _t in range(steps):
            for i in range(robots):
                z ^= z >> _S12
                z ^= z << _S25
                z ^= z >> _S27
                h = two_pi * np.float32((z * _M) >> _S11)
                x[i] += lf * np.cos(h)
                y[i] += lf * np.sin(h)
        out[r] = (x.sum() + y.sum()) / robots
    return out

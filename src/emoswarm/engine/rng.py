"""A counter-based random stream: every draw is a pure function of (seed, run, step, robot, stream).

No generator state is carried, so a run's draws do not depend on which other runs share its
batch, on the thread that computes it, or on the order in which work finishes. The mixing
function is SplitMix64's finaliser (Steele, Lea and Flood 2014), applied to the counters in
two rounds; its output passes BigCrush when fed a counter, which is all we ask of it.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_C_ROBOT = np.uint64(0xD1B54A32D192ED03)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53

#: Streams: which purpose a draw serves, so that no two purposes share a draw.
STREAM_HEADING = 0
STREAM_SHARE = 1
STREAM_SCATTER_R = 2
STREAM_SCATTER_A = 3
STREAM_PREY_X = 4
STREAM_PREY_Y = 5
STREAM_PREY_KIND = 6
# Streams of the body model (engine/bodies.py), apart from the point model's so that its draws
# are untouched: the point model's runs stay what they were with every body option off.
STREAM_TURN = 16  # correlated walk: heading change
STREAM_HEADING_INIT = 17  # heading at release
STREAM_DETECT = 18  # does a robot on a patch notice the prey
STREAM_RADIO_LOSS = 19  # per (listener, inviter): is the invite lost
STREAM_RANGE_NOISE_A = 20  # per (listener, inviter): the measured distance's noise (two draws)
STREAM_RANGE_NOISE_B = 21

#: Step counters used for draws made before the first step (initial state).
INIT_STEP = np.uint64(1) << np.uint64(40)


@njit(inline="always", cache=True)
def mix64(z: uint64) -> uint64:
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", cache=True)
def run_key(seed: int, run: int) -> uint64:
    """The key of one run: everything random in the run derives from it."""
    return mix64(mix64(uint64(seed) * _GOLDEN + uint64(1)) ^ (uint64(run) * _C_ROBOT))


@njit(inline="always", cache=True)
def uniform(key: uint64, step: uint64, robot: int, stream: int) -> float:
    """A double in [0, 1), the draw of ``robot`` for ``stream`` at ``step`` of a run."""
    return draw(step_key(key, step), robot, stream)


@njit(inline="always", cache=True)
def step_key(key: uint64, step: uint64) -> uint64:
    """The first half of :func:`uniform`, shared by every draw of one step of a run."""
    return mix64(key ^ (uint64(step) * _GOLDEN))


@njit(inline="always", cache=True)
def draw(step_key: uint64, robot: int, stream: int) -> float:
    """The second half of :func:`uniform`: ``draw(step_key(key, step), ...) == uniform(key, step, ...)``."""
    h = mix64(step_key ^ (uint64(robot) * _C_ROBOT + uint64(stream)))
    return float(h >> _S11) * _TO_UNIT

"""An obviously correct, slow reference of one time step, in plain Python and NumPy.

It is written from MODEL.md, not from the kernel: whole-array operations where the rule is
about all robots at once, explicit loops where it is about one robot's choice. It uses the
kernel's random bits (``emoswarm.engine.rng.uniform`` and ``bits``) so that the two can be
compared exactly, and turns a heading's bits into a unit vector with its own plain-Python copy
of the polynomial that MODEL.md ("Headings") describes.
"""

from __future__ import annotations

import math

import numpy as np

from emoswarm.engine import rng
from emoswarm.engine.kernel import (
    DIRECTED_SEARCH,
    GRAZING,
    RANDOM_SEARCH,
    SHUT_DOWN,
    T_FULL,
    T_GRAZE_STEPS,
    T_INVITE_STEPS,
    T_INVITERS,
    T_REMOVED,
    Params,
    State,
)
from emoswarm.engine.rng import STREAM_HEADING, STREAM_SHARE, bits, step_key, uniform


def unit_heading(h: int) -> tuple[float, float]:
    """MODEL.md, "Headings": phi = (top 53 bits) * pi/4 / 2**53; bit 0 swaps, bits 1, 2 negate."""
    phi = (h >> 11) * (math.pi / 4 / 2**53)
    z = phi * phi
    sin_coeffs = (rng._S1, rng._S2, rng._S3, rng._S4, rng._S5, rng._S6)
    cos_coeffs = (rng._C1, rng._C2, rng._C3, rng._C4, rng._C5, rng._C6)
    s_poly = 0.0
    for a in reversed(sin_coeffs[1:]):
        s_poly = (s_poly + a) * z
    c_poly = 0.0
    for a in reversed(cos_coeffs[1:]):
        c_poly = (c_poly + a) * z
    s = phi + phi * z * (sin_coeffs[0] + s_poly)
    c = 1.0 - 0.5 * z + z * z * (cos_coeffs[0] + c_poly)
    if h & 1:
        c, s = s, c
    return (-c if h & 2 else c), (-s if h & 4 else s)


def copy_state(s: State) -> State:
    return State(*(np.array(a, copy=True) for a in s))


def reference_step(p: Params, s0: State, key: np.uint64, t: int) -> State:
    """The state after step t, computed from the state before it (which is left unchanged)."""
    s = copy_state(s0)
    key = np.uint64(key)  # a Python int would be typed int64 by the compiled draws
    n = p.robots
    b = s.behaviour
    l = p.step_length

    # 1. listen to the invites of the previous step, then move
    inviters = np.flatnonzero(s0.inviting)
    for i in range(n):
        if b[i] not in (RANDOM_SEARCH, DIRECTED_SEARCH):
            continue
        d2 = (s0.x[inviters] - s0.x[i]) ** 2 + (s0.y[inviters] - s0.y[i]) ** 2
        heard = d2 <= p.invite_range**2
        if heard.any():
            j = inviters[heard][np.argmin(d2[heard])]
            tx, ty = s0.x[j], s0.y[j]
            if b[i] == DIRECTED_SEARCH and p.commit:
                now = (s0.target_x[i] - s0.x[i]) ** 2 + (s0.target_y[i] - s0.y[i]) ** 2
                if d2[heard].min() < now:
                    s.target_x[i], s.target_y[i] = tx, ty
            else:
                s.target_x[i], s.target_y[i] = tx, ty
            b[i] = DIRECTED_SEARCH
        elif b[i] == DIRECTED_SEARCH and not p.commit:
            b[i] = RANDOM_SEARCH
        if b[i] == RANDOM_SEARCH:
            ux, uy = unit_heading(
                int(bits(np.uint64(step_key(key, np.uint64(t))), i, STREAM_HEADING))
            )
            s.x[i] = s0.x[i] + l * ux
            s.y[i] = s0.y[i] + l * uy
        else:
            dx, dy = s.target_x[i] - s0.x[i], s.target_y[i] - s0.y[i]
            d = math.sqrt(dx * dx + dy * dy)
            if d <= l:
                s.x[i], s.y[i] = s.target_x[i], s.target_y[i]
            else:
                s.x[i] = s0.x[i] + l * dx / d
                s.y[i] = s0.y[i] + l * dy / d

    # 2. detect: a searching robot on a patch with prey left settles on the nearest one
    for i in range(n):
        if b[i] not in (RANDOM_SEARCH, DIRECTED_SEARCH):
            continue
        d2 = (s.x[i] - s.prey_x) ** 2 + (s.y[i] - s.prey_y) ** 2
        on = (d2 <= p.patch_radius**2) & (s.prey_left > 0)
        if on.any():
            b[i] = GRAZING
            s.patch[i] = np.flatnonzero(on)[np.argmin(d2[on])]
        elif b[i] == DIRECTED_SEARCH and (s.x[i], s.y[i]) == (s.target_x[i], s.target_y[i]):
            b[i] = RANDOM_SEARCH

    # 3. graze
    s.grazed[:] = False
    settled = np.flatnonzero(b == GRAZING)
    want = {i: min(p.graze_rate, p.capacity - s.load[i]) for i in settled}
    for k in range(s.prey_x.size):
        on_k = [i for i in settled if s.patch[i] == k]
        if sum(want[i] for i in on_k) > s.prey_left[k]:
            if p.share_random:
                on_k.sort(key=lambda i: uniform(key, np.uint64(t), int(i), STREAM_SHARE))
            gets = {}
            for i in on_k:
                gets[i] = min(want[i], s.prey_left[k])
                s.prey_left[k] -= gets[i]
        else:
            gets = {i: want[i] for i in on_k}
            for i in on_k:
                s.prey_left[k] -= gets[i]
        for i in on_k:
            if gets[i] > 0:
                s.load[i] += gets[i]
                s.tally[T_REMOVED] += gets[i]
                s.tally[T_GRAZE_STEPS] += 1
                s.grazed[i] = True
    for i in settled:
        if s.load[i] >= p.capacity:
            b[i] = SHUT_DOWN
            s.tally[T_FULL] += 1
        elif p.exhausted_search and not s.grazed[i] and s.prey_left[s.patch[i]] <= 0:
            b[i] = RANDOM_SEARCH
            s.patch[i] = -1

    # 4. emotions of every robot still working
    alive = b != SHUT_DOWN
    g = s.grazed
    d2 = (s.x[:, None] - s.x[None, :]) ** 2 + (s.y[:, None] - s.y[None, :]) ** 2
    near = (d2 <= p.company_radius**2) & g[None, :] & ~np.eye(n, dtype=bool)
    company = near.sum(axis=1) >= p.company_count
    h = np.where(g, s0.hunger - p.hunger_down, s0.hunger + p.hunger_up)
    lv = np.where(g & company, s0.loneliness - p.loneliness_down, s0.loneliness + p.loneliness_up)
    s.hunger[alive] = np.clip(h, 1.0, 100.0)[alive]
    s.loneliness[alive] = np.clip(lv, 1.0, 100.0)[alive]

    # 5. invites, heard at the next step
    if p.boundary_high:
        hh, lh = s.hunger >= p.hunger_threshold, s.loneliness >= p.loneliness_threshold
    else:
        hh, lh = s.hunger > p.hunger_threshold, s.loneliness > p.loneliness_threshold
    state = 2 * hh.astype(int) + lh.astype(int)
    in_states = (p.invite_mask >> state) & 1 == 1
    s.inviting[:] = g & (b == GRAZING) & in_states
    who = np.flatnonzero(s.inviting)
    s.tally[T_INVITERS] = who.size
    s.tally[T_INVITE_STEPS] += who.size
    return s

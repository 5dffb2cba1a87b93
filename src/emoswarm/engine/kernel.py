"""The step kernel: one time step of the swarm as a sequence of compiled stages.

A step is, in this order (MODEL.md, "Timing"):

1. ``listen_and_move``: searching robots hear the invites broadcast at the previous step, pick
   the nearest inviter in range (directed search), then move: a random heading of length l in
   random search, a straight step of length l toward the target in directed search.
2. ``detect``: a searching robot standing on a patch with prey left settles to graze.
3. ``graze``: settled robots remove up to R_G each, never past their capacity nor past what the
   patch holds; a full robot shuts down.
4. ``update_emotions``: hunger falls after grazing and rises otherwise; loneliness falls when
   grazing in company and rises otherwise; both stay in [1, 100].
5. ``decide_invites``: a robot that grazed this step invites when its emotional state is one of
   its heuristic's; the invite is heard at the next step (synchronous update).

All state lives in the arrays of a :class:`State`; parameters in a :class:`Params`. The stages
know nothing of files, plots or the command line.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange, uint64

from emoswarm.engine.rng import (
    INIT_STEP,
    STREAM_HEADING,
    STREAM_PREY_X,
    STREAM_PREY_Y,
    STREAM_SCATTER_A,
    STREAM_SCATTER_R,
    STREAM_SHARE,
    run_key,
    uniform,
)

#: Behaviours (MODEL.md, "Behaviours"); inviting is a flag on top of grazing.
RANDOM_SEARCH = 0
DIRECTED_SEARCH = 1
GRAZING = 2
SHUT_DOWN = 3

BEHAVIOURS = ("random search", "directed search", "grazing", "shut down")

TWO_PI = 2.0 * np.pi
# Draws for one patch's placement are made at INIT_STEP + attempt; this many attempts at most.
MAX_PLACEMENT_ATTEMPTS = 100_000

# Slots of State.tally.
T_INVITERS = 0  # inviters broadcasting at the previous step
T_REMOVED = 1  # prey removed so far
T_INVITE_STEPS = 2  # robot-steps of inviting so far
T_GRAZE_STEPS = 3  # robot-steps of grazing (prey removed) so far
T_FULL = 4  # robots shut down with a full container


class Params(NamedTuple):
    """Scalars and small arrays of one configuration + heuristic, as the kernel reads them."""

    steps: int
    robots: int
    field_size: float
    step_length: float
    capacity: float
    graze_rate: float
    release_x: np.ndarray  # float64[points]
    release_y: np.ndarray
    scatter: float
    patch_content: np.ndarray  # float64[patches], initial content of each patch
    patch_radius: float
    patch_overlap: bool
    patch_inside: bool
    invite_range: float
    commit: bool  # directed search keeps its target when the signal is lost
    exhausted_search: bool  # a robot on an empty patch goes back to random search
    share_random: bool  # contested patches serve robots in random order (else by index)
    hunger_initial: float
    hunger_up: float
    hunger_down: float
    loneliness_initial: float
    loneliness_up: float
    loneliness_down: float
    company_radius: float
    company_count: int
    hunger_threshold: float
    loneliness_threshold: float
    boundary_high: bool  # a value equal to the threshold counts as high
    invite_mask: int  # bit 2 * hunger_high + loneliness_high set: invite in that state


class State(NamedTuple):
    """Structure of arrays of one run. Robots are indexed 0..robots-1, patches 0..patches-1."""

    x: np.ndarray  # float64[robots] position
    y: np.ndarray
    behaviour: np.ndarray  # int8[robots], RANDOM_SEARCH .. SHUT_DOWN
    hunger: np.ndarray  # float64[robots], in [1, 100]
    loneliness: np.ndarray  # float64[robots], in [1, 100]
    load: np.ndarray  # float64[robots], in [0, capacity]
    target_x: np.ndarray  # float64[robots], directed-search target
    target_y: np.ndarray
    patch: np.ndarray  # int32[robots], patch being grazed, -1 if none
    grazed: np.ndarray  # bool[robots], removed prey in this step
    inviting: np.ndarray  # bool[robots], broadcasting in this step (heard at the next)
    inviters: np.ndarray  # int32[robots], first tally[T_INVITERS] entries: who broadcast
    prey_x: np.ndarray  # float64[patches]
    prey_y: np.ndarray
    prey_left: np.ndarray  # float64[patches], content left
    demand: np.ndarray  # float64[patches], scratch: what settled robots ask of each patch
    tally: np.ndarray  # float64[5], see T_*


# --------------------------------------------------------------------------- initial state


@njit(cache=True)
def new_state(p: Params) -> State:
    n = p.robots
    k = p.patch_content.shape[0]
    return State(
        np.zeros(n),
        np.zeros(n),
        np.zeros(n, np.int8),
        np.full(n, p.hunger_initial),
        np.full(n, p.loneliness_initial),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.full(n, -1, np.int32),
        np.zeros(n, np.bool_),
        np.zeros(n, np.bool_),
        np.zeros(n, np.int32),
        np.zeros(k),
        np.zeros(k),
        p.patch_content.copy(),
        np.zeros(k),
        np.zeros(5),
    )


@njit(cache=True)
def place_prey(p: Params, s: State, key: uint64) -> None:
    """Patch centres uniform in the field (or in the part where a whole patch fits).

    Without overlap, a centre closer than two radii to an earlier one is drawn again.
    """
    r = p.patch_radius
    lo = r if p.patch_inside else 0.0
    span = p.field_size - 2.0 * lo
    for j in range(s.prey_x.shape[0]):
        for attempt in range(MAX_PLACEMENT_ATTEMPTS):
            step = INIT_STEP + uint64(attempt)
            px = lo + span * uniform(key, step, j, STREAM_PREY_X)
            py = lo + span * uniform(key, step, j, STREAM_PREY_Y)
            ok = True
            if not p.patch_overlap:
                for i in range(j):
                    dx = px - s.prey_x[i]
                    dy = py - s.prey_y[i]
                    if dx * dx + dy * dy < 4.0 * r * r:
                        ok = False
                        break
            if ok:
                break
        # The caller checks beforehand that the patches fit (engine.check_fits); past the
        # attempts the last draw is kept rather than looping forever.
        s.prey_x[j] = px
        s.prey_y[j] = py


@njit(cache=True)
def release(p: Params, s: State, key: uint64) -> None:
    """Robots split evenly among the release points in order, optionally scattered."""
    n = p.robots
    m = p.release_x.shape[0]
    for i in range(n):
        point = (i * m) // n
        x0 = p.release_x[point]
        y0 = p.release_y[point]
        if p.scatter > 0.0:
            rad = p.scatter * np.sqrt(uniform(key, INIT_STEP, i, STREAM_SCATTER_R))
            ang = TWO_PI * uniform(key, INIT_STEP, i, STREAM_SCATTER_A)
            x0 += rad * np.cos(ang)
            y0 += rad * np.sin(ang)
        s.x[i] = x0
        s.y[i] = y0


@njit(cache=True)
def initial_state(p: Params, key: uint64) -> State:
    s = new_state(p)
    place_prey(p, s, key)
    release(p, s, key)
    return s


# --------------------------------------------------------------------------- stages


@njit(inline="always", cache=True)
def _nearest_inviter(s: State, i: int, range2: float) -> int:
    best = -1
    best_d2 = range2
    for q in range(int(s.tally[T_INVITERS])):
        j = s.inviters[q]
        dx = s.x[j] - s.x[i]
        dy = s.y[j] - s.y[i]
        d2 = dx * dx + dy * dy
        if d2 <= best_d2:
            best_d2 = d2
            best = j
    return best


@njit(cache=True)
def listen_and_move(p: Params, s: State, key: uint64, step: int) -> None:
    """Stage 1: hear last step's invites, then take one step of random or directed search."""
    range2 = p.invite_range * p.invite_range
    l = p.step_length
    for i in range(p.robots):
        b = s.behaviour[i]
        if b == GRAZING or b == SHUT_DOWN:
            continue
        j = _nearest_inviter(s, i, range2) if s.tally[T_INVITERS] > 0 else -1
        if j >= 0:
            if b == DIRECTED_SEARCH and p.commit:
                # A committed recruit switches only to a closer signal than its target.
                dx = s.target_x[i] - s.x[i]
                dy = s.target_y[i] - s.y[i]
                ex = s.x[j] - s.x[i]
                ey = s.y[j] - s.y[i]
                if ex * ex + ey * ey < dx * dx + dy * dy:
                    s.target_x[i] = s.x[j]
                    s.target_y[i] = s.y[j]
            else:
                s.target_x[i] = s.x[j]
                s.target_y[i] = s.y[j]
            s.behaviour[i] = DIRECTED_SEARCH
            b = DIRECTED_SEARCH
        elif b == DIRECTED_SEARCH and not p.commit:
            s.behaviour[i] = RANDOM_SEARCH
            b = RANDOM_SEARCH
        if b == RANDOM_SEARCH:
            heading = TWO_PI * uniform(key, uint64(step), i, STREAM_HEADING)
            s.x[i] += l * np.cos(heading)
            s.y[i] += l * np.sin(heading)
        else:
            dx = s.target_x[i] - s.x[i]
            dy = s.target_y[i] - s.y[i]
            d = np.sqrt(dx * dx + dy * dy)
            if d <= l:
                s.x[i] = s.target_x[i]
                s.y[i] = s.target_y[i]
            else:
                s.x[i] += l * dx / d
                s.y[i] += l * dy / d


@njit(cache=True)
def detect(p: Params, s: State) -> None:
    """Stage 2: a searching robot on a patch with prey left settles there to graze.

    A recruit that reached its target and found no prey goes back to random search.
    """
    r2 = p.patch_radius * p.patch_radius
    for i in range(p.robots):
        b = s.behaviour[i]
        if b != RANDOM_SEARCH and b != DIRECTED_SEARCH:
            continue
        best = -1
        best_d2 = r2
        for k in range(s.prey_x.shape[0]):
            if s.prey_left[k] <= 0.0:
                continue
            dx = s.x[i] - s.prey_x[k]
            dy = s.y[i] - s.prey_y[k]
            d2 = dx * dx + dy * dy
            if d2 <= best_d2:
                best_d2 = d2
                best = k
        if best >= 0:
            s.behaviour[i] = GRAZING
            s.patch[i] = best
        elif b == DIRECTED_SEARCH and s.x[i] == s.target_x[i] and s.y[i] == s.target_y[i]:
            s.behaviour[i] = RANDOM_SEARCH


@njit(cache=True)
def graze(p: Params, s: State, key: uint64, step: int) -> None:
    """Stage 3: settled robots remove prey at rate R_G until full; full robots shut down.

    When the robots on a patch ask for more than it holds, they are served one at a time in a
    random order (graze.share = "random") or by robot index ("index").
    """
    s.demand[:] = 0.0
    for i in range(p.robots):
        s.grazed[i] = False
        if s.behaviour[i] == GRAZING:
            s.demand[s.patch[i]] += min(p.graze_rate, p.capacity - s.load[i])
    for k in range(s.demand.shape[0]):
        if s.demand[k] > s.prey_left[k]:
            _serve_contested(p, s, key, step, k)
            s.demand[k] = -1.0  # served: its robots must not take again below
    for i in range(p.robots):
        if s.behaviour[i] == GRAZING and s.demand[s.patch[i]] >= 0.0:
            _take(p, s, i, s.patch[i], min(p.graze_rate, p.capacity - s.load[i]))
    for i in range(p.robots):
        if s.behaviour[i] != GRAZING:
            continue
        if s.load[i] >= p.capacity:
            s.behaviour[i] = SHUT_DOWN
            s.tally[T_FULL] += 1.0
        elif p.exhausted_search and not s.grazed[i] and s.prey_left[s.patch[i]] <= 0.0:
            s.behaviour[i] = RANDOM_SEARCH
            s.patch[i] = -1


@njit(inline="always", cache=True)
def _take(p: Params, s: State, i: int, k: int, amount: float) -> None:
    if amount > 0.0:
        s.load[i] += amount
        s.prey_left[k] -= amount
        s.tally[T_REMOVED] += amount
        s.tally[T_GRAZE_STEPS] += 1.0
        s.grazed[i] = True


@njit(cache=True)
def _serve_contested(p: Params, s: State, key: uint64, step: int, k: int) -> None:
    """Serve every robot settled on patch k, in share order, until the patch is empty."""
    count = 0
    for i in range(p.robots):
        if s.behaviour[i] == GRAZING and s.patch[i] == k:
            count += 1
    who = np.empty(count, np.int64)
    order_key = np.empty(count)
    c = 0
    for i in range(p.robots):
        if s.behaviour[i] == GRAZING and s.patch[i] == k:
            who[c] = i
            order_key[c] = uniform(key, uint64(step), i, STREAM_SHARE) if p.share_random else i
            c += 1
    for q in np.argsort(order_key, kind="mergesort"):
        i = who[q]
        want = min(p.graze_rate, p.capacity - s.load[i], s.prey_left[k])
        _take(p, s, i, k, want)


@njit(cache=True)
def update_emotions(p: Params, s: State) -> None:
    """Stage 4: the hunger and loneliness update rules, both bounded in [1, 100].

    "Increase or decrease H ... depending on whether a robot has grazed prey in the current
    time step or not." "Increase or decrease L ... depending on whether a grazing robot is
    within a certain proximity of other grazing robots. Keep increasing L when the robot is
    not grazing in the current time step." Shut-down robots no longer update.
    """
    c2 = p.company_radius * p.company_radius
    for i in range(p.robots):
        if s.behaviour[i] == SHUT_DOWN:
            continue
        if s.grazed[i]:
            h = s.hunger[i] - p.hunger_down
            company = 0
            for j in range(p.robots):
                if j != i and s.grazed[j]:
                    dx = s.x[j] - s.x[i]
                    dy = s.y[j] - s.y[i]
                    if dx * dx + dy * dy <= c2:
                        company += 1
                        if company >= p.company_count:
                            break
            if company >= p.company_count:
                lv = s.loneliness[i] - p.loneliness_down
            else:
                lv = s.loneliness[i] + p.loneliness_up
        else:
            h = s.hunger[i] + p.hunger_up
            lv = s.loneliness[i] + p.loneliness_up
        s.hunger[i] = min(100.0, max(1.0, h))
        s.loneliness[i] = min(100.0, max(1.0, lv))


@njit(inline="always", cache=True)
def emotional_state(p: Params, hunger: float, loneliness: float) -> int:
    """0..3 = HL-LL, HL-LH, HH-LL, HH-LH (bit 2 * hunger_high + loneliness_high)."""
    if p.boundary_high:
        hh = hunger >= p.hunger_threshold
        lh = loneliness >= p.loneliness_threshold
    else:
        hh = hunger > p.hunger_threshold
        lh = loneliness > p.loneliness_threshold
    return 2 * int(hh) + int(lh)


@njit(cache=True)
def decide_invites(p: Params, s: State) -> None:
    """Stage 5: a robot that grazed this step and is not full invites in its heuristic's states."""
    n_inv = 0
    for i in range(p.robots):
        inv = False
        if s.grazed[i] and s.behaviour[i] == GRAZING:
            inv = (p.invite_mask >> emotional_state(p, s.hunger[i], s.loneliness[i])) & 1 == 1
        s.inviting[i] = inv
        if inv:
            s.inviters[n_inv] = i
            n_inv += 1
    s.tally[T_INVITERS] = n_inv
    s.tally[T_INVITE_STEPS] += n_inv


@njit(cache=True)
def step(p: Params, s: State, key: uint64, t: int) -> None:
    """One time step t (0-based) of one run."""
    listen_and_move(p, s, key, t)
    detect(p, s)
    graze(p, s, key, t)
    update_emotions(p, s)
    decide_invites(p, s)


# --------------------------------------------------------------------------- runs


@njit(cache=True)
def _snapshot(s: State, rec: tuple, t: int) -> None:
    rx, ry, rb, rinv, rh, rl, rload, rprey = rec[0], rec[1], rec[2], rec[3], rec[4], rec[5], rec[6], rec[7]
    rx[t] = s.x
    ry[t] = s.y
    rb[t] = s.behaviour
    rinv[t] = s.inviting
    rh[t] = s.hunger
    rl[t] = s.loneliness
    rload[t] = s.load
    rprey[t] = s.prey_left


@njit(cache=True)
def simulate_run(
    p: Params, seed: int, run: int, curve: np.ndarray, record: bool, rec: tuple
) -> np.ndarray:
    """One whole run; fills ``curve[t]`` with prey removed after step t+1, returns tallies.

    When ``record`` is set, ``rec`` receives the state before the first step and after each.
    """
    key = run_key(seed, run)
    s = initial_state(p, key)
    half = 0.5 * p.patch_content.sum()
    steps_to_half = -1.0
    if record:
        _snapshot(s, rec, 0)
        rec[8][0] = s.prey_x
        rec[9][0] = s.prey_y
    for t in range(p.steps):
        step(p, s, key, t)
        curve[t] = s.tally[T_REMOVED]
        if steps_to_half < 0 and s.tally[T_REMOVED] >= half:
            steps_to_half = t + 1.0
        if record:
            _snapshot(s, rec, t + 1)
    out = np.empty(5)
    out[0] = s.tally[T_REMOVED]
    out[1] = s.tally[T_INVITE_STEPS]
    out[2] = s.tally[T_GRAZE_STEPS]
    out[3] = s.tally[T_FULL]
    out[4] = steps_to_half
    return out


@njit(parallel=True, cache=True)
def simulate_runs(p: Params, seed: int, runs: np.ndarray, curves: np.ndarray) -> np.ndarray:
    """Many runs in parallel: row q of the result is run ``runs[q]``'s tallies."""
    out = np.empty((runs.shape[0], 5))
    rec = empty_record()
    for q in prange(runs.shape[0]):
        out[q] = simulate_run(p, seed, runs[q], curves[q], False, rec)
    return out


@njit(cache=True)
def empty_record() -> tuple:
    return (
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros((1, 1), np.int8),
        np.zeros((1, 1), np.bool_),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.zeros((1, 1)),
    )

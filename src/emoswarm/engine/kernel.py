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

Every neighbour query goes through a uniform grid (``grid.py``), so that a step costs O(robots +
patches): the inviters of the previous step are binned into cells at least one invite range
wide; each cell lists the patches whose disc can reach it (detection scans one list); the
grazing robots are sorted by patch (contested patches and company look only at the robots of a
patch and of the patches near it). Ties between equally near inviters or patches go to the
lowest index, as a full scan in index order with a strict ``<`` would.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange, uint64

from emoswarm.engine.grid import bin_discs, bin_points, cell_of, neighbour_lists
from emoswarm.engine.rng import (
    INIT_STEP,
    STREAM_HEADING,
    STREAM_PREY_X,
    STREAM_PREY_Y,
    STREAM_SCATTER_A,
    STREAM_SCATTER_R,
    STREAM_SHARE,
    draw,
    run_key,
    step_key,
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
    invite_cells: int  # cells per axis of the inviters' grid (edge >= invite_range)
    patch_cells: int  # cells per axis of the patches' grid (detection)
    near_cells: int  # cells per axis of the grid finding patches near each other (company)
    place_cells: int  # cells per axis of the grid checking overlap when placing patches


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
    # Indices of the run's patches, fixed once they are placed:
    patch_cell_start: np.ndarray  # int32[patch_cells**2 + 1]: CSR, patches that reach a cell
    patch_cell_items: np.ndarray  # int32[...]
    near_start: np.ndarray  # int32[patches + 1]: CSR, patches whose robots can keep company
    near_items: np.ndarray  # int32[...]
    # Scratch rebuilt in every step (see SCRATCH):
    invite_start: np.ndarray  # int32[invite_cells**2 + 1]: CSR, last step's inviters by cell
    invite_items: np.ndarray  # int32[robots]
    invite_reps: np.ndarray  # int32[robots]: inviters, one per position
    graze_start: np.ndarray  # int32[patches + 1]: CSR, grazing robots by patch, index order
    graze_items: np.ndarray  # int32[robots]


#: Fields of State that are scratch space of a step, not state.
SCRATCH = (
    "demand",
    "invite_start",
    "invite_items",
    "invite_reps",
    "graze_start",
    "graze_items",
)


# --------------------------------------------------------------------------- initial state


@njit(cache=True)
def new_state(p: Params) -> State:
    """A run's arrays before prey and robots are placed (the patch indices still empty)."""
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
        np.zeros(1, np.int32),
        np.zeros(0, np.int32),
        np.zeros(1, np.int32),
        np.zeros(0, np.int32),
        np.zeros(p.invite_cells * p.invite_cells + 1, np.int32),
        np.zeros(n, np.int32),
        np.zeros(n, np.int32),
        np.zeros(k + 1, np.int32),
        np.zeros(n, np.int32),
    )


@njit(cache=True)
def place_prey(p: Params, s: State, key: uint64) -> None:
    """Patch centres uniform in the field (or in the part where a whole patch fits).

    Without overlap, a centre closer than two radii to an earlier one is drawn again (the
    earlier centres are kept in a grid of cells at least two radii wide, as linked lists).
    """
    r = p.patch_radius
    lo = r if p.patch_inside else 0.0
    span = p.field_size - 2.0 * lo
    nc = p.place_cells
    scale = nc / p.field_size
    head = np.full(nc * nc, -1, np.int32)
    after = np.full(s.prey_x.shape[0], -1, np.int32)
    for j in range(s.prey_x.shape[0]):
        for attempt in range(MAX_PLACEMENT_ATTEMPTS):
            step = INIT_STEP + uint64(attempt)
            px = lo + span * uniform(key, step, j, STREAM_PREY_X)
            py = lo + span * uniform(key, step, j, STREAM_PREY_Y)
            if p.patch_overlap or not _overlaps(px, py, 4.0 * r * r, s, head, after, nc, scale):
                break
        # The caller checks beforehand that the patches fit (engine.check_fits); past the
        # attempts the last draw is kept rather than looping forever.
        s.prey_x[j] = px
        s.prey_y[j] = py
        c = cell_of(py, scale, nc) * nc + cell_of(px, scale, nc)
        after[j] = head[c]
        head[c] = j


@njit(cache=True)
def _overlaps(
    px: float,
    py: float,
    d2_min: float,
    s: State,
    head: np.ndarray,
    after: np.ndarray,
    nc: int,
    scale: float,
) -> bool:
    cx = cell_of(px, scale, nc)
    cy = cell_of(py, scale, nc)
    for gy in range(max(0, cy - 1), min(nc, cy + 2)):
        for gx in range(max(0, cx - 1), min(nc, cx + 2)):
            i = head[gy * nc + gx]
            while i >= 0:
                dx = px - s.prey_x[i]
                dy = py - s.prey_y[i]
                if dx * dx + dy * dy < d2_min:
                    return True
                i = after[i]
    return False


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
    cell_start, cell_items = bin_discs(
        s.prey_x, s.prey_y, p.patch_radius, p.patch_cells, p.field_size
    )
    # Two robots grazing on patches k and m are within company_radius only if the centres
    # are within company_radius + 2 radii.
    near_start, near_items = neighbour_lists(
        s.prey_x,
        s.prey_y,
        p.company_radius + 2.0 * p.patch_radius,
        p.near_cells,
        p.field_size,
    )
    return State(
        s.x,
        s.y,
        s.behaviour,
        s.hunger,
        s.loneliness,
        s.load,
        s.target_x,
        s.target_y,
        s.patch,
        s.grazed,
        s.inviting,
        s.inviters,
        s.prey_x,
        s.prey_y,
        s.prey_left,
        s.demand,
        s.tally,
        cell_start,
        cell_items,
        near_start,
        near_items,
        s.invite_start,
        s.invite_items,
        s.invite_reps,
        s.graze_start,
        s.graze_items,
    )


# --------------------------------------------------------------------------- stages
#
# The stages take the arrays they touch as arguments, never the State, and are compiled as
# functions of their own. Handing a tuple of arrays to a function, inlined or not, takes and
# drops a reference to every array in it (NRT_incref/NRT_decref, an atomic operation each);
# handing the State (26 arrays) down through inlined stages cost several hundred of these per
# step, most of a step's time (perf: 60 % of a one-robot run). Numba prunes the references a
# small separate function takes to its arguments, unless an exception path leaves it (hence
# error_model="numpy" where a stage divides: its divisors are never zero). simulate_run takes
# the arrays out of the State once per run.


@njit(inline="always", cache=True)
def listen_and_move(p: Params, s: State, key: uint64, step: int) -> None:
    """Stage 1: hear last step's invites, then take one step of random or directed search."""
    heard = s.tally[T_INVITERS] > 0
    if heard:
        _bin_inviters(
            p,
            s.x,
            s.y,
            s.inviting,
            s.invite_reps,
            s.graze_start,
            s.graze_items,
            s.invite_start,
            s.invite_items,
        )
    move(
        p,
        s.x,
        s.y,
        s.behaviour,
        s.target_x,
        s.target_y,
        heard,
        s.invite_start,
        s.invite_items,
        key,
        step,
        0,
        p.robots,
    )


@njit(cache=True, error_model="numpy")
def move(
    p: Params,
    x: np.ndarray,
    y: np.ndarray,
    behaviour: np.ndarray,
    target_x: np.ndarray,
    target_y: np.ndarray,
    heard: bool,
    start: np.ndarray,
    items: np.ndarray,
    key: uint64,
    step: int,
    lo: int,
    hi: int,
) -> None:
    """Stage 1 for robots lo..hi-1, once the inviters are binned: listen, then move."""
    range2 = p.invite_range * p.invite_range
    l = p.step_length
    commit = p.commit
    nc = p.invite_cells
    scale = nc / p.field_size
    hk = step_key(key, uint64(step))
    for i in range(lo, hi):
        b = behaviour[i]
        if b in (GRAZING, SHUT_DOWN):
            continue
        j = _nearest_inviter(nc, scale, x, y, start, items, i, range2) if heard else -1
        if j >= 0:
            if b == DIRECTED_SEARCH and commit:
                # A committed recruit switches only to a closer signal than its target.
                dx = target_x[i] - x[i]
                dy = target_y[i] - y[i]
                ex = x[j] - x[i]
                ey = y[j] - y[i]
                if ex * ex + ey * ey < dx * dx + dy * dy:
                    target_x[i] = x[j]
                    target_y[i] = y[j]
            else:
                target_x[i] = x[j]
                target_y[i] = y[j]
            behaviour[i] = DIRECTED_SEARCH
            b = DIRECTED_SEARCH
        elif b == DIRECTED_SEARCH and not commit:
            behaviour[i] = RANDOM_SEARCH
            b = RANDOM_SEARCH
        if b == RANDOM_SEARCH:
            heading = TWO_PI * draw(hk, i, STREAM_HEADING)
            x[i] += l * np.cos(heading)
            y[i] += l * np.sin(heading)
        else:
            dx = target_x[i] - x[i]
            dy = target_y[i] - y[i]
            d = np.sqrt(dx * dx + dy * dy)
            if d <= l:
                x[i] = target_x[i]
                y[i] = target_y[i]
            else:
                x[i] += l * dx / d
                y[i] += l * dy / d


@njit(cache=True)
def _bin_inviters(
    p: Params,
    x: np.ndarray,
    y: np.ndarray,
    inviting: np.ndarray,
    reps: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
    invite_start: np.ndarray,
    invite_items: np.ndarray,
) -> None:
    """Last step's inviters into the grid, one per position: the lowest index of those there.

    Recruits stop exactly on their inviter's position, so inviters pile up on a few points of
    each patch; a query needs only the lowest-indexed inviter of each point, the one that wins
    the tie. Inviters graze, so they stay put while the others move; they are found by patch
    in the grazers' lists of the last graze stage (index order within a patch).
    """
    n = 0
    for k in range(graze_start.shape[0] - 1):
        first = n
        for q in range(graze_start[k], graze_start[k + 1]):
            j = graze_items[q]
            if not inviting[j]:
                continue
            seen = False
            for r in range(first, n):
                m = reps[r]
                if x[m] == x[j] and y[m] == y[j]:
                    seen = True
                    break
            if not seen:
                reps[n] = j
                n += 1
    bin_points(x, y, reps, n, p.invite_cells, p.field_size, invite_start, invite_items)


@njit(inline="always", cache=True)
def _nearest_inviter(
    nc: int,
    scale: float,
    x: np.ndarray,
    y: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    i: int,
    range2: float,
) -> int:
    """The nearest inviter within range (lowest index among equals), -1 if none is heard."""
    cx = cell_of(x[i], scale, nc)
    cy = cell_of(y[i], scale, nc)
    best = -1
    best_d2 = range2
    for gy in range(max(0, cy - 1), min(nc, cy + 2)):
        for gx in range(max(0, cx - 1), min(nc, cx + 2)):
            c = gy * nc + gx
            for q in range(start[c], start[c + 1]):
                j = items[q]
                dx = x[j] - x[i]
                dy = y[j] - y[i]
                d2 = dx * dx + dy * dy
                if d2 < best_d2 or (d2 == best_d2 and (best < 0 or j < best)):
                    best_d2 = d2
                    best = j
    return best


@njit(inline="always", cache=True)
def detect(p: Params, s: State) -> None:
    """Stage 2: a searching robot on a patch with prey left settles there to graze.

    It settles on the nearest such patch (lowest index among equals). A recruit that reached
    its target and found no prey goes back to random search.
    """
    detect_robots(
        p,
        s.x,
        s.y,
        s.behaviour,
        s.patch,
        s.target_x,
        s.target_y,
        s.prey_x,
        s.prey_y,
        s.prey_left,
        s.patch_cell_start,
        s.patch_cell_items,
        0,
        p.robots,
    )


@njit(cache=True, error_model="numpy")
def detect_robots(
    p: Params,
    x: np.ndarray,
    y: np.ndarray,
    behaviour: np.ndarray,
    patch: np.ndarray,
    target_x: np.ndarray,
    target_y: np.ndarray,
    prey_x: np.ndarray,
    prey_y: np.ndarray,
    prey_left: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Stage 2 for robots lo..hi-1 (start/items: the patches that reach each cell)."""
    r2 = p.patch_radius * p.patch_radius
    nc = p.patch_cells
    scale = nc / p.field_size
    for i in range(lo, hi):
        b = behaviour[i]
        if b != RANDOM_SEARCH and b != DIRECTED_SEARCH:
            continue
        c = cell_of(y[i], scale, nc) * nc + cell_of(x[i], scale, nc)
        best = -1
        best_d2 = r2
        for q in range(start[c], start[c + 1]):
            k = items[q]
            if prey_left[k] <= 0.0:
                continue
            dx = x[i] - prey_x[k]
            dy = y[i] - prey_y[k]
            d2 = dx * dx + dy * dy
            if d2 < best_d2 or (d2 == best_d2 and (best < 0 or k < best)):
                best_d2 = d2
                best = k
        if best >= 0:
            behaviour[i] = GRAZING
            patch[i] = best
        elif b == DIRECTED_SEARCH and x[i] == target_x[i] and y[i] == target_y[i]:
            behaviour[i] = RANDOM_SEARCH


@njit(cache=True)
def graze(
    p: Params,
    behaviour: np.ndarray,
    load: np.ndarray,
    grazed: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    demand: np.ndarray,
    tally: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    key: uint64,
    step: int,
) -> None:
    """Stage 3: settled robots remove prey at rate R_G until full; full robots shut down.

    Patch by patch, in index order. When the robots on a patch ask for more than it holds,
    they are served one at a time in a random order (graze.share = "random") or by robot
    index ("index"); otherwise each takes what it asks.
    """
    rate = p.graze_rate
    capacity = p.capacity
    _sort_grazers(rate, capacity, behaviour, load, patch, grazed, demand, start, items)
    for k in range(prey_left.shape[0]):
        if start[k + 1] == start[k] or prey_left[k] <= 0.0:
            continue  # nobody here, or nothing left for those who settled
        if demand[k] > prey_left[k]:
            _serve_contested(
                p, key, step, k, items, start[k], start[k + 1], load, grazed, prey_left, tally
            )
        else:
            for q in range(start[k], start[k + 1]):
                i = items[q]
                want = min(rate, capacity - load[i])
                if want > 0.0:
                    _take(load, grazed, prey_left, tally, i, k, want)
    exhausted_search = p.exhausted_search
    for i in range(behaviour.shape[0]):
        if behaviour[i] != GRAZING:
            continue
        if load[i] >= capacity:
            behaviour[i] = SHUT_DOWN
            tally[T_FULL] += 1.0
        elif exhausted_search and not grazed[i] and prey_left[patch[i]] <= 0.0:
            behaviour[i] = RANDOM_SEARCH
            patch[i] = -1


@njit(inline="always", cache=True)
def _sort_grazers(
    rate: float,
    capacity: float,
    behaviour: np.ndarray,
    load: np.ndarray,
    patch: np.ndarray,
    grazed: np.ndarray,
    demand: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
) -> None:
    """Grazing robots by patch (CSR start/items, index order), and what each patch is asked."""
    patches = demand.shape[0]
    for k in range(patches):
        demand[k] = 0.0
    for k in range(patches + 1):
        start[k] = 0
    robots = behaviour.shape[0]
    for i in range(robots):
        grazed[i] = False
        if behaviour[i] == GRAZING:
            k = patch[i]
            demand[k] += min(rate, capacity - load[i])
            start[k + 1] += 1
    for k in range(patches):
        start[k + 1] += start[k]
    for i in range(robots):
        if behaviour[i] == GRAZING:
            k = patch[i]
            items[start[k]] = i
            start[k] += 1
    for k in range(patches, 0, -1):
        start[k] = start[k - 1]
    start[0] = 0


@njit(cache=True)
def _take(
    load: np.ndarray,
    grazed: np.ndarray,
    prey_left: np.ndarray,
    tally: np.ndarray,
    i: int,
    k: int,
    amount: float,
) -> None:
    """Robot i removes ``amount`` > 0 from patch k (no branch: Numba prunes its references)."""
    load[i] += amount
    prey_left[k] -= amount
    tally[T_REMOVED] += amount
    tally[T_GRAZE_STEPS] += 1.0
    grazed[i] = True


@njit(cache=True)
def _serve_contested(
    p: Params,
    key: uint64,
    step: int,
    k: int,
    items: np.ndarray,
    a: int,
    b: int,
    load: np.ndarray,
    grazed: np.ndarray,
    prey_left: np.ndarray,
    tally: np.ndarray,
) -> None:
    """Serve the robots ``items[a:b]`` settled on patch k (index order), in share order, until empty."""
    who = items[a:b]
    if p.share_random:
        order_key = np.empty(who.shape[0])
        for c in range(who.shape[0]):
            order_key[c] = uniform(key, uint64(step), who[c], STREAM_SHARE)
        order = np.argsort(order_key, kind="mergesort")
    else:
        order = np.arange(who.shape[0])
    for q in order:
        i = who[q]
        want = min(p.graze_rate, p.capacity - load[i], prey_left[k])
        if want > 0.0:
            _take(load, grazed, prey_left, tally, i, k, want)


@njit(inline="always", cache=True)
def update_emotions(p: Params, s: State) -> None:
    """Stage 4: the hunger and loneliness update rules, both bounded in [1, 100].

    "Increase or decrease H ... depending on whether a robot has grazed prey in the current
    time step or not." "Increase or decrease L ... depending on whether a grazing robot is
    within a certain proximity of other grazing robots. Keep increasing L when the robot is
    not grazing in the current time step." Shut-down robots no longer update.

    Company is looked for among the robots that grazed on patch[i] or on a patch near it
    (State.near_*: centres within company_radius + 2 radii).
    """
    update_robots(
        p,
        s.behaviour,
        s.grazed,
        s.hunger,
        s.loneliness,
        s.x,
        s.y,
        s.patch,
        s.near_start,
        s.near_items,
        s.graze_start,
        s.graze_items,
        0,
        p.robots,
    )


@njit(cache=True)
def update_robots(
    p: Params,
    behaviour: np.ndarray,
    grazed: np.ndarray,
    hunger: np.ndarray,
    loneliness: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    patch: np.ndarray,
    near_start: np.ndarray,
    near_items: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Stage 4 for robots lo..hi-1."""
    c2 = p.company_radius * p.company_radius
    count = p.company_count
    h_up, h_down = p.hunger_up, p.hunger_down
    l_up, l_down = p.loneliness_up, p.loneliness_down
    for i in range(lo, hi):
        if behaviour[i] == SHUT_DOWN:
            continue
        if grazed[i]:
            h = hunger[i] - h_down
            k = patch[i]
            if _in_company(
                count, x, y, grazed, near_start, near_items, graze_start, graze_items, i, k, c2
            ):
                lv = loneliness[i] - l_down
            else:
                lv = loneliness[i] + l_up
        else:
            h = hunger[i] + h_up
            lv = loneliness[i] + l_up
        hunger[i] = min(100.0, max(1.0, h))
        loneliness[i] = min(100.0, max(1.0, lv))


@njit(inline="always", cache=True)
def _in_company(
    company_count: int,
    x: np.ndarray,
    y: np.ndarray,
    grazed: np.ndarray,
    near_start: np.ndarray,
    near_items: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
    i: int,
    k: int,
    c2: float,
) -> bool:
    """At least company_count other robots that grazed this step are within company_radius."""
    company = 0
    for a in range(near_start[k], near_start[k + 1]):
        m = near_items[a]
        for q in range(graze_start[m], graze_start[m + 1]):
            j = graze_items[q]
            if j != i and grazed[j]:
                dx = x[j] - x[i]
                dy = y[j] - y[i]
                if dx * dx + dy * dy <= c2:
                    company += 1
                    if company >= company_count:
                        return True
    return False


@njit(inline="always", cache=True)
def emotional_state(
    boundary_high: bool,
    hunger_threshold: float,
    loneliness_threshold: float,
    hunger: float,
    loneliness: float,
) -> int:
    """0..3 = HL-LL, HL-LH, HH-LL, HH-LH (bit 2 * hunger_high + loneliness_high)."""
    if boundary_high:
        hh = hunger >= hunger_threshold
        lh = loneliness >= loneliness_threshold
    else:
        hh = hunger > hunger_threshold
        lh = loneliness > loneliness_threshold
    return 2 * int(hh) + int(lh)


@njit(cache=True)
def decide_invites(
    p: Params,
    grazed: np.ndarray,
    behaviour: np.ndarray,
    hunger: np.ndarray,
    loneliness: np.ndarray,
    inviting: np.ndarray,
    inviters: np.ndarray,
    tally: np.ndarray,
) -> None:
    """Stage 5: a robot that grazed this step and is not full invites in its heuristic's states."""
    mask = p.invite_mask
    high, h_thr, l_thr = p.boundary_high, p.hunger_threshold, p.loneliness_threshold
    n_inv = 0
    for i in range(behaviour.shape[0]):
        inv = False
        if grazed[i] and behaviour[i] == GRAZING:
            inv = (mask >> emotional_state(high, h_thr, l_thr, hunger[i], loneliness[i])) & 1 == 1
        inviting[i] = inv
        if inv:
            inviters[n_inv] = i
            n_inv += 1
    tally[T_INVITERS] = n_inv
    tally[T_INVITE_STEPS] += n_inv


@njit(inline="always", cache=True)
def step(p: Params, s: State, key: uint64, t: int) -> None:
    """One time step t (0-based) of one run."""
    listen_and_move(p, s, key, t)
    detect(p, s)
    graze(
        p,
        s.behaviour,
        s.load,
        s.grazed,
        s.patch,
        s.prey_left,
        s.demand,
        s.tally,
        s.graze_start,
        s.graze_items,
        key,
        t,
    )
    update_emotions(p, s)
    decide_invites(
        p, s.grazed, s.behaviour, s.hunger, s.loneliness, s.inviting, s.inviters, s.tally
    )


# --------------------------------------------------------------------------- runs


@njit(cache=True)
def _snapshot(s: State, rec: tuple, t: int) -> None:
    rx, ry, rb, rinv, rh, rl, rload, rprey = (
        rec[0],
        rec[1],
        rec[2],
        rec[3],
        rec[4],
        rec[5],
        rec[6],
        rec[7],
    )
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
    # The stages of :func:`step`, with the State's arrays taken out once for the whole run.
    x, y, behaviour, hunger, loneliness, load = (
        s.x,
        s.y,
        s.behaviour,
        s.hunger,
        s.loneliness,
        s.load,
    )
    target_x, target_y, patch, grazed, inviting, inviters = (
        s.target_x,
        s.target_y,
        s.patch,
        s.grazed,
        s.inviting,
        s.inviters,
    )
    prey_x, prey_y, prey_left, demand, tally = s.prey_x, s.prey_y, s.prey_left, s.demand, s.tally
    patch_start, patch_items, near_start, near_items = (
        s.patch_cell_start,
        s.patch_cell_items,
        s.near_start,
        s.near_items,
    )
    invite_start, invite_items, invite_reps = s.invite_start, s.invite_items, s.invite_reps
    graze_start, graze_items = s.graze_start, s.graze_items
    n = p.robots
    for t in range(p.steps):
        heard = tally[T_INVITERS] > 0
        if heard:
            _bin_inviters(
                p, x, y, inviting, invite_reps, graze_start, graze_items, invite_start, invite_items
            )
        move(
            p, x, y, behaviour, target_x, target_y, heard, invite_start, invite_items, key, t, 0, n
        )
        detect_robots(
            p,
            x,
            y,
            behaviour,
            patch,
            target_x,
            target_y,
            prey_x,
            prey_y,
            prey_left,
            patch_start,
            patch_items,
            0,
            n,
        )
        graze(
            p,
            behaviour,
            load,
            grazed,
            patch,
            prey_left,
            demand,
            tally,
            graze_start,
            graze_items,
            key,
            t,
        )
        update_robots(
            p,
            behaviour,
            grazed,
            hunger,
            loneliness,
            x,
            y,
            patch,
            near_start,
            near_items,
            graze_start,
            graze_items,
            0,
            n,
        )
        decide_invites(p, grazed, behaviour, hunger, loneliness, inviting, inviters, tally)
        curve[t] = tally[T_REMOVED]
        if steps_to_half < 0 and tally[T_REMOVED] >= half:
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


@njit(parallel=True, cache=True)
def swarm_step(p: Params, s: State, key: uint64, t: int, chunks: int) -> None:
    """One time step of one big swarm: the per-robot stages split in chunks over the threads.

    The same stages as :func:`step`, in the same order, with the same result: within stages
    1, 2 and 4 a robot writes only its own entries and reads only entries that the stage does
    not write (inviters graze, so they do not move). Grazing, which shares patches, and the
    list of inviters stay sequential.
    """
    n = p.robots
    heard = s.tally[T_INVITERS] > 0
    if heard:
        _bin_inviters(
            p,
            s.x,
            s.y,
            s.inviting,
            s.invite_reps,
            s.graze_start,
            s.graze_items,
            s.invite_start,
            s.invite_items,
        )
    for c in prange(chunks):
        move(
            p,
            s.x,
            s.y,
            s.behaviour,
            s.target_x,
            s.target_y,
            heard,
            s.invite_start,
            s.invite_items,
            key,
            t,
            c * n // chunks,
            (c + 1) * n // chunks,
        )
    for c in prange(chunks):
        detect_robots(
            p,
            s.x,
            s.y,
            s.behaviour,
            s.patch,
            s.target_x,
            s.target_y,
            s.prey_x,
            s.prey_y,
            s.prey_left,
            s.patch_cell_start,
            s.patch_cell_items,
            c * n // chunks,
            (c + 1) * n // chunks,
        )
    graze(
        p,
        s.behaviour,
        s.load,
        s.grazed,
        s.patch,
        s.prey_left,
        s.demand,
        s.tally,
        s.graze_start,
        s.graze_items,
        key,
        t,
    )
    for c in prange(chunks):
        update_robots(
            p,
            s.behaviour,
            s.grazed,
            s.hunger,
            s.loneliness,
            s.x,
            s.y,
            s.patch,
            s.near_start,
            s.near_items,
            s.graze_start,
            s.graze_items,
            c * n // chunks,
            (c + 1) * n // chunks,
        )
    decide_invites(
        p, s.grazed, s.behaviour, s.hunger, s.loneliness, s.inviting, s.inviters, s.tally
    )


@njit(cache=True)
def simulate_swarm(p: Params, seed: int, run: int, curve: np.ndarray, chunks: int) -> np.ndarray:
    """One run of a big swarm with :func:`swarm_step`; the same result as :func:`simulate_run`."""
    key = run_key(seed, run)
    s = initial_state(p, key)
    half = 0.5 * p.patch_content.sum()
    steps_to_half = -1.0
    for t in range(p.steps):
        swarm_step(p, s, key, t, chunks)
        curve[t] = s.tally[T_REMOVED]
        if steps_to_half < 0 and s.tally[T_REMOVED] >= half:
            steps_to_half = t + 1.0
    out = np.empty(5)
    out[0] = s.tally[T_REMOVED]
    out[1] = s.tally[T_INVITE_STEPS]
    out[2] = s.tally[T_GRAZE_STEPS]
    out[3] = s.tally[T_FULL]
    out[4] = steps_to_half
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

"""The step kernel: one time step of the swarm as a sequence of compiled stages.

A step is, in this order (MODEL.md, "Timing"):

1. ``bin_inviters``: the invites broadcast at the previous step go into a grid, one per place
   (``mark_inviter_cells`` marks the cells near one); ``listen``: a searching robot hears
   those invites and picks the nearest inviter in range (directed search); with no invites,
   ``lose_signal`` sends live recruits back to random search.
2. ``move``: a random heading of length l in random search (``rng.heading``), a straight step
   of length l toward the target in directed search; ``detect``: a robot that now stands on a
   patch with prey left settles there to graze.
3. ``graze``: settled robots (in settle mode not those left on an empty patch) remove up to
   R_G each, never past their capacity nor past what the patch holds; a full robot shuts
   down. (swarm_step runs it as ``mark_grazers``, over the threads, and ``graze_marked``.)
4. ``emotions_and_invites``: hunger falls after grazing and rises otherwise; loneliness falls
   when grazing in company and rises otherwise; both stay in [1, 100]. Then a robot that
   grazed this step invites when its emotional state is one of its heuristic's; the invite is
   heard at the next step (synchronous update). ``tally_invites`` counts the invites.

All state lives in the arrays of a :class:`State`; parameters in a :class:`Params`. The stages
know nothing of files, plots or the command line. Prey amounts (contents, loads, rates,
capacities) are held in exact units of ``1 / UNITS_PER_PREY`` prey (``engine.make_params``).

Every neighbour query goes through a uniform grid (``grid.py``), so that a step costs O(robots +
patches): the inviters of the previous step are binned into cells at least one invite range
wide; each cell lists the patches whose disc can reach it (detection scans one list); the
grazing robots are sorted by patch (contested patches and company look only at the robots of a
patch and of the patches near it). Ties between equally near inviters or patches go to the
lowest index, as a full scan in index order with a strict ``<`` would.

How the stages get their arrays: each stage is a compiled function whose parameters are ``p``,
then any of ``key``, ``t`` (the step), ``lo``, ``hi`` (its robots, for a stage in
``PER_ROBOT``), then State fields *by their names*. The callers, :func:`step`,
:func:`simulate_run`, :func:`record_run` and :func:`swarm_step`, are generated from
:data:`STEP` and the stages' parameter lists (``_generate``; ``print(kernel.GENERATED)`` shows
their source): each takes the State's arrays out once and hands every stage the arrays it
names. Handing the State itself to a function, inlined or not, takes and drops a reference to
each of its arrays (an atomic NRT_incref/NRT_decref each): through five stages per step that
was most of a small swarm's step (perf: 60 % of a one-robot run). The stages are
``inline="always"``: a call of a compiled function passes each array as seven machine words,
and through six calls per step that was some 50 ns of the fixed cost of a step (87 ns against
35 ns inlined, one robot, one thread). Nothing in a step may leave an exception path, which
would keep the references to the arrays: the callers and stages use error_model="numpy" (no
divisor in a step is ever zero) and nothing in a step allocates.

To add a field to the state: add it to :class:`State` (name, dtype and size in its comment)
and, at the same position, to the ``State(...)`` built in :func:`initial_state`; add it to
:data:`SCRATCH` if it is a step's scratch space; then name it as a parameter of each stage
that reads or writes it. No call site is edited by hand.
"""

from __future__ import annotations

import inspect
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
    bits,
    heading,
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

#: Prey amounts in the kernel are whole numbers of units of 1 / UNITS_PER_PREY prey, held in
#: float64 (exact below 2**53 units): sums and differences of them are exact, so a rate such as
#: 0.1 empties a patch of 7 in exactly 70 steps and no content goes below zero (MODEL.md).
UNITS_PER_PREY = 1_000_000.0

# Slots of State.tally.
T_INVITERS = 0  # inviters broadcasting at the previous step
T_REMOVED = 1  # prey removed so far (units)
T_INVITE_STEPS = 2  # robot-steps of inviting so far
T_GRAZE_STEPS = 3  # robot-steps of grazing (prey removed) so far
T_FULL = 4  # robots shut down with a full container


class Params(NamedTuple):
    """Scalars and small arrays of one configuration + heuristic, as the kernel reads them."""

    steps: int
    robots: int
    field_size: float
    step_length: float
    capacity: float  # units (UNITS_PER_PREY per prey)
    graze_rate: float  # units per step
    release_x: np.ndarray  # float64[points]
    release_y: np.ndarray
    scatter: float
    patch_content: np.ndarray  # float64[patches], initial content of each patch (units)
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
    load: np.ndarray  # float64[robots], in [0, capacity] (units)
    target_x: np.ndarray  # float64[robots], directed-search target
    target_y: np.ndarray
    patch: np.ndarray  # int32[robots], patch being grazed, -1 if none
    grazed: np.ndarray  # bool[robots], removed prey in this step (and scratch in swarm_step)
    inviting: np.ndarray  # bool[robots], broadcasting in this step (heard at the next)
    prey_x: np.ndarray  # float64[patches]
    prey_y: np.ndarray
    prey_left: np.ndarray  # float64[patches], content left (units)
    demand: np.ndarray  # float64[patches], scratch: what settled robots ask of each patch
    tally: np.ndarray  # float64[5], see T_*
    # Indices of the run's patches, fixed once they are placed:
    patch_cell_start: np.ndarray  # int32[patch_cells**2 + 1]: CSR, patches that reach a cell
    patch_cell_items: np.ndarray  # int32[...]
    patch_cell_x: np.ndarray  # float64[...]: the centre of patch_cell_items[q], beside it
    patch_cell_y: np.ndarray
    near_start: np.ndarray  # int32[patches + 1]: CSR, patches whose robots can keep company
    near_items: np.ndarray  # int32[...]
    # Scratch rebuilt in every step (see SCRATCH):
    invite_start: np.ndarray  # int32[invite_cells**2 + 1]: CSR, last step's inviters by cell
    invite_items: np.ndarray  # int32[robots]
    invite_near: np.ndarray  # uint8[invite_cells**2]: 1 where the cell or a neighbour has one
    invite_reps: np.ndarray  # int32[robots]: inviters, one per position
    graze_start: np.ndarray  # int32[patches + 1]: CSR, the robots graze served, by patch, in
    # index order (settled ones; in settle mode not those on an empty patch)
    graze_items: np.ndarray  # int32[robots]


#: Fields of State that are scratch space of a step, not state.
SCRATCH = (
    "demand",
    "invite_start",
    "invite_items",
    "invite_near",
    "invite_reps",
    "graze_start",
    "graze_items",
)


# --------------------------------------------------------------------------- initial state


@njit(cache=True)
def place_prey(p: Params, key: uint64) -> tuple[np.ndarray, np.ndarray]:
    """Patch centres uniform in the field (or in the part where a whole patch fits).

    Without overlap, a centre closer than two radii to an earlier one is drawn again (the
    earlier centres are kept in a grid of cells at least two radii wide, as linked lists).
    """
    r = p.patch_radius
    lo = r if p.patch_inside else 0.0
    span = p.field_size - 2.0 * lo
    nc = p.place_cells
    scale = nc / p.field_size
    k = p.patch_content.shape[0]
    prey_x = np.zeros(k)
    prey_y = np.zeros(k)
    head = np.full(nc * nc, -1, np.int32)
    after = np.full(k, -1, np.int32)
    for j in range(k):
        for attempt in range(MAX_PLACEMENT_ATTEMPTS):
            step = INIT_STEP + uint64(attempt)
            px = lo + span * uniform(key, step, j, STREAM_PREY_X)
            py = lo + span * uniform(key, step, j, STREAM_PREY_Y)
            if p.patch_overlap or not _overlaps(
                px, py, 4.0 * r * r, prey_x, prey_y, head, after, nc, scale
            ):
                break
        # The caller checks beforehand that the patches fit (engine.check_fits); past the
        # attempts the last draw is kept rather than looping forever.
        prey_x[j] = px
        prey_y[j] = py
        c = cell_of(py, scale, nc) * nc + cell_of(px, scale, nc)
        after[j] = head[c]
        head[c] = j
    return prey_x, prey_y


@njit(cache=True)
def _overlaps(
    px: float,
    py: float,
    d2_min: float,
    prey_x: np.ndarray,
    prey_y: np.ndarray,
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
                dx = px - prey_x[i]
                dy = py - prey_y[i]
                if dx * dx + dy * dy < d2_min:
                    return True
                i = after[i]
    return False


@njit(cache=True)
def release(p: Params, key: uint64) -> tuple[np.ndarray, np.ndarray]:
    """Robots split evenly among the release points in order, optionally scattered."""
    n = p.robots
    m = p.release_x.shape[0]
    x = np.zeros(n)
    y = np.zeros(n)
    for i in range(n):
        point = (i * m) // n
        x0 = p.release_x[point]
        y0 = p.release_y[point]
        if p.scatter > 0.0:
            rad = p.scatter * np.sqrt(uniform(key, INIT_STEP, i, STREAM_SCATTER_R))
            ang = TWO_PI * uniform(key, INIT_STEP, i, STREAM_SCATTER_A)
            x0 += rad * np.cos(ang)
            y0 += rad * np.sin(ang)
        x[i] = x0
        y[i] = y0
    return x, y


@njit(cache=True)
def initial_state(p: Params, key: uint64) -> State:
    """A run's state at release: prey placed, robots at their release points, indices built.

    ``key`` is a run's uint64 key (``run_key``); a plain int from Python is taken as its 64
    bits (KEY_BITS)."""
    key = uint64(key)
    n = p.robots
    k = p.patch_content.shape[0]
    prey_x, prey_y = place_prey(p, key)
    x, y = release(p, key)
    cell_start, cell_items = bin_discs(prey_x, prey_y, p.patch_radius, p.patch_cells, p.field_size)
    # Two robots grazing on patches k and m are within company_radius only if the centres
    # are within company_radius + 2 radii.
    near_start, near_items = neighbour_lists(
        prey_x, prey_y, p.company_radius + 2.0 * p.patch_radius, p.near_cells, p.field_size
    )
    return State(
        x,
        y,
        np.zeros(n, np.int8),  # behaviour
        np.full(n, p.hunger_initial),
        np.full(n, p.loneliness_initial),
        np.zeros(n),  # load
        np.zeros(n),  # target_x
        np.zeros(n),  # target_y
        np.full(n, -1, np.int32),  # patch
        np.zeros(n, np.bool_),  # grazed
        np.zeros(n, np.bool_),  # inviting
        prey_x,
        prey_y,
        p.patch_content.copy(),  # prey_left
        np.zeros(k),  # demand
        np.zeros(5),  # tally
        cell_start,
        cell_items,
        prey_x[cell_items],  # patch_cell_x
        prey_y[cell_items],  # patch_cell_y
        near_start,
        near_items,
        np.zeros(p.invite_cells * p.invite_cells + 1, np.int32),  # invite_start
        np.zeros(n, np.int32),  # invite_items
        np.zeros(p.invite_cells * p.invite_cells, np.uint8),  # invite_near
        np.zeros(n, np.int32),  # invite_reps
        np.zeros(k + 1, np.int32),  # graze_start
        np.zeros(n, np.int32),  # graze_items
    )


# --------------------------------------------------------------------------- stages
#
# Each stage names the State fields it takes as its parameters (see the module docstring).
# Whatever a stage calls with arrays is inline="always": a call of a compiled function with
# arrays makes the caller take and drop a reference to each (graze kept 12 such pairs per
# step, half the fixed cost of a step, until its helpers were inlined).
#
# ROBOT_LOOPS: a stage's loop over its robots runs on an unsigned index,
# ``range(uint64(lo), uint64(hi))``. Numba gives every array access with a signed index a
# branch for negative indices (counted from the end); with lo = 0 written in the caller LLVM
# drops it, but in swarm_step's chunks lo is a variable and the branch stayed, which kept the
# move from compiling to vector instructions (10.8 against 4.1 ns per robot on one thread,
# 6.5 on two; with the unsigned index 2.3 on two). A robot index compared with a signed one
# is converted first (``uint64(j) != i``): Numba compares a signed with an unsigned integer
# as floats.


@njit(inline="always", cache=True, error_model="numpy")
def bin_inviters(
    p: Params,
    x: np.ndarray,
    y: np.ndarray,
    inviting: np.ndarray,
    invite_reps: np.ndarray,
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
                m = invite_reps[r]
                if x[m] == x[j] and y[m] == y[j]:
                    seen = True
                    break
            if not seen:
                invite_reps[n] = j
                n += 1
    bin_points(x, y, invite_reps, n, p.invite_cells, p.field_size, invite_start, invite_items)


@njit(inline="always", cache=True, error_model="numpy")
def mark_inviter_cells(p: Params, invite_start: np.ndarray, invite_near: np.ndarray) -> None:
    """Mark the cells that hold an inviter or touch one that does (3 x 3 around each).

    A robot hears an inviter only from its own cell or an adjacent one, so a robot whose cell is
    unmarked skips the scan of the nine cells: in a big field most robots are far from every
    inviter, and the mark is one byte in a small array where the scan reads nine cells' lists.
    """
    nc = p.invite_cells
    for c in range(nc * nc):
        invite_near[c] = 0
    for cy in range(nc):
        for cx in range(nc):
            c = cy * nc + cx
            if invite_start[c + 1] == invite_start[c]:
                continue
            for gy in range(max(0, cy - 1), min(nc, cy + 2)):
                for gx in range(max(0, cx - 1), min(nc, cx + 2)):
                    invite_near[gy * nc + gx] = 1


@njit(inline="always", cache=True, error_model="numpy")
def listen(
    p: Params,
    lo: int,
    hi: int,
    x: np.ndarray,
    y: np.ndarray,
    behaviour: np.ndarray,
    target_x: np.ndarray,
    target_y: np.ndarray,
    invite_start: np.ndarray,
    invite_items: np.ndarray,
    invite_near: np.ndarray,
) -> None:
    """Stage 1 for robots lo..hi-1: a searching robot that hears an inviter in range takes the
    nearest (lowest index among equals) as its target, in directed search; a live recruit that
    hears none goes back to random search (a committed one keeps its target, and switches only
    to a closer signal). Inviters graze and do not move, so this reads only their positions."""
    range2 = p.invite_range * p.invite_range
    commit = p.commit
    nc = p.invite_cells
    scale = nc / p.field_size
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        b = behaviour[i]
        if b in (GRAZING, SHUT_DOWN):
            continue
        j = -1
        cx = cell_of(x[i], scale, nc)
        cy = cell_of(y[i], scale, nc)
        if invite_near[cy * nc + cx]:
            j = _nearest_inviter(nc, cx, cy, x, y, invite_start, invite_items, i, range2)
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
        elif b == DIRECTED_SEARCH and not commit:
            behaviour[i] = RANDOM_SEARCH


@njit(inline="always", cache=True, error_model="numpy")
def lose_signal(p: Params, lo: int, hi: int, behaviour: np.ndarray) -> None:
    """Stage 1 when nobody invited at the previous step: live recruits go back to random search."""
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        if behaviour[i] == DIRECTED_SEARCH:
            behaviour[i] = RANDOM_SEARCH


@njit(inline="always", cache=True, error_model="numpy")
def move(
    p: Params,
    key: uint64,
    t: int,
    lo: int,
    hi: int,
    x: np.ndarray,
    y: np.ndarray,
    behaviour: np.ndarray,
    target_x: np.ndarray,
    target_y: np.ndarray,
) -> None:
    """Stage 2 for robots lo..hi-1: a step of length l, along a random heading (``rng.heading``)
    in random search, toward the target in directed search (onto it when it is nearer than l);
    grazing and shut-down robots stay.

    No branch: every robot's heading and step toward its target are computed and a select
    keeps the one its behaviour takes, so that the loop compiles to vector instructions.
    """
    l = p.step_length
    hk = step_key(key, uint64(t))
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        b = behaviour[i]
        ux, uy = heading(bits(hk, i, STREAM_HEADING))
        dx = target_x[i] - x[i]
        dy = target_y[i] - y[i]
        d = np.sqrt(dx * dx + dy * dy)
        near = d <= l
        # (d = 0 divides by zero in lanes that take the target itself: error_model="numpy")
        xd = target_x[i] if near else x[i] + l * dx / d
        yd = target_y[i] if near else y[i] + l * dy / d
        xr = x[i] + l * ux
        yr = y[i] + l * uy
        if b == RANDOM_SEARCH:
            x[i] = xr
            y[i] = yr
        elif b == DIRECTED_SEARCH:
            x[i] = xd
            y[i] = yd


@njit(inline="always", cache=True, error_model="numpy")
def detect(
    p: Params,
    lo: int,
    hi: int,
    x: np.ndarray,
    y: np.ndarray,
    behaviour: np.ndarray,
    target_x: np.ndarray,
    target_y: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    patch_cell_start: np.ndarray,
    patch_cell_items: np.ndarray,
    patch_cell_x: np.ndarray,
    patch_cell_y: np.ndarray,
) -> None:
    """Stage 3 for robots lo..hi-1: a searching robot that stands in the disc of a patch with
    prey left settles there to graze (the nearest; lowest index among equals); a recruit that
    reached its target and found no prey goes back to random search. Reads only the robot's
    own position and the patches, which no robot's move changes."""
    r2 = p.patch_radius * p.patch_radius
    pc = p.patch_cells
    pscale = pc / p.field_size
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        b = behaviour[i]
        if b in (GRAZING, SHUT_DOWN):
            continue
        xi = x[i]
        yi = y[i]
        c = cell_of(yi, pscale, pc) * pc + cell_of(xi, pscale, pc)
        best = -1
        best_d2 = r2
        for q in range(patch_cell_start[c], patch_cell_start[c + 1]):
            # The centres are read beside the list, the patch's content only for a patch
            # within reach: most robots are on no patch, and far from what the patch holds.
            dx = xi - patch_cell_x[q]
            dy = yi - patch_cell_y[q]
            d2 = dx * dx + dy * dy
            if d2 > best_d2:
                continue
            k = patch_cell_items[q]
            if (d2 < best_d2 or best < 0 or k < best) and prey_left[k] > 0.0:
                best_d2 = d2
                best = k
        if best >= 0:
            behaviour[i] = GRAZING
            patch[i] = best
        elif b == DIRECTED_SEARCH and xi == target_x[i] and yi == target_y[i]:
            behaviour[i] = RANDOM_SEARCH


@njit(inline="always", cache=True)
def _nearest_inviter(
    nc: int,
    cx: int,
    cy: int,
    x: np.ndarray,
    y: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    i: int,
    range2: float,
) -> int:
    """The nearest inviter within range of robot i in cell (cx, cy) (lowest index among
    equals), -1 if none is heard."""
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


@njit(inline="always", cache=True, error_model="numpy")
def graze(
    p: Params,
    key: uint64,
    t: int,
    behaviour: np.ndarray,
    load: np.ndarray,
    grazed: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    demand: np.ndarray,
    tally: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
) -> None:
    """Stage 3: settled robots remove prey at rate R_G until full; full robots shut down.

    Patch by patch, in index order. When the robots on a patch ask for more than it holds,
    they are served one at a time in a random order (graze.share = "random") or by robot
    index ("index"); otherwise each takes what it asks. Amounts are whole units, so every
    comparison and difference here is exact.

    With graze.on_exhausted = "settle", a robot settled on an empty patch is not served: it
    stays there for good and never grazes, invites or keeps anyone company (only robots that
    grazed this step do), and no patch refills. Late in a run most settled robots are such
    (70 % of the robots of a 1e6 swarm at step 1000), and the lists of a step walked them all.
    """
    settle = not p.exhausted_search
    rate = p.graze_rate
    capacity = p.capacity
    start, items = graze_start, graze_items
    _clear_lists(demand, start)
    for i in range(behaviour.shape[0]):
        grazed[i] = False
        if behaviour[i] == GRAZING:
            k = patch[i]
            if settle and prey_left[k] <= 0.0:
                continue
            demand[k] += min(rate, capacity - load[i])
            start[k + 1] += 1
    _prefix(start)
    for i in range(behaviour.shape[0]):
        if behaviour[i] == GRAZING:
            k = patch[i]
            if settle and prey_left[k] <= 0.0:
                continue
            items[start[k]] = i
            start[k] += 1
    _shift(start)
    _serve(p, key, t, behaviour, load, grazed, patch, prey_left, demand, tally, start, items)


@njit(inline="always", cache=True, error_model="numpy")
def mark_grazers(
    p: Params,
    lo: int,
    hi: int,
    behaviour: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    grazed: np.ndarray,
) -> None:
    """swarm_step's stage 3a for robots lo..hi-1 (over the threads): mark in ``grazed`` the
    settled robots that graze serves, for graze_marked."""
    settle = not p.exhausted_search
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        if behaviour[i] == GRAZING:
            grazed[i] = not settle or prey_left[patch[i]] > 0.0
        else:
            grazed[i] = False


@njit(inline="always", cache=True, error_model="numpy")
def graze_marked(
    p: Params,
    key: uint64,
    t: int,
    behaviour: np.ndarray,
    load: np.ndarray,
    grazed: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    demand: np.ndarray,
    tally: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
) -> None:
    """swarm_step's stage 3b: graze for the robots that mark_grazers marked in ``grazed``
    (the same lists and service as graze; the marks are cleared)."""
    rate = p.graze_rate
    capacity = p.capacity
    start, items = graze_start, graze_items
    _clear_lists(demand, start)
    for i in range(grazed.shape[0]):
        if grazed[i]:
            k = patch[i]
            demand[k] += min(rate, capacity - load[i])
            start[k + 1] += 1
    _prefix(start)
    for i in range(grazed.shape[0]):
        if grazed[i]:
            grazed[i] = False
            k = patch[i]
            items[start[k]] = i
            start[k] += 1
    _shift(start)
    _serve(p, key, t, behaviour, load, grazed, patch, prey_left, demand, tally, start, items)


@njit(inline="always", cache=True)
def _clear_lists(demand: np.ndarray, start: np.ndarray) -> None:
    for k in range(demand.shape[0]):
        demand[k] = 0.0
    for k in range(start.shape[0]):
        start[k] = 0


@njit(inline="always", cache=True)
def _prefix(start: np.ndarray) -> None:
    """Counts (in start[k + 1]) to the cursors of a counting sort (start[k])."""
    for k in range(start.shape[0] - 1):
        start[k + 1] += start[k]


@njit(inline="always", cache=True)
def _shift(start: np.ndarray) -> None:
    """The cursors, run through their cells, back to the cells' starts."""
    for k in range(start.shape[0] - 1, 0, -1):
        start[k] = start[k - 1]
    start[0] = 0


@njit(inline="always", cache=True)
def _serve(
    p: Params,
    key: uint64,
    t: int,
    behaviour: np.ndarray,
    load: np.ndarray,
    grazed: np.ndarray,
    patch: np.ndarray,
    prey_left: np.ndarray,
    demand: np.ndarray,
    tally: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
) -> None:
    """Serve the lists patch by patch (demand[k]: what patch k's robots ask), then shut down
    the full robots (and, with graze.on_exhausted = "search", send a robot of an empty patch
    that got nothing back to random search)."""
    rate = p.graze_rate
    capacity = p.capacity
    for k in range(prey_left.shape[0]):
        if start[k + 1] == start[k] or prey_left[k] <= 0.0:
            continue  # nobody here, or nothing left for those who settled
        if demand[k] > prey_left[k]:
            _serve_contested(
                p, key, t, k, items, start[k], start[k + 1], load, grazed, prey_left, tally
            )
        else:
            for q in range(start[k], start[k + 1]):
                i = items[q]
                want = min(rate, capacity - load[i])
                if want > 0.0:
                    _take(load, grazed, prey_left, tally, i, k, want)
    exhausted_search = p.exhausted_search
    for q in range(start[start.shape[0] - 1]):  # the robots served (the lists hold them all)
        i = items[q]
        if load[i] >= capacity:
            behaviour[i] = SHUT_DOWN
            tally[T_FULL] += 1.0
        elif exhausted_search and not grazed[i] and prey_left[patch[i]] <= 0.0:
            behaviour[i] = RANDOM_SEARCH
            patch[i] = -1


@njit(inline="always", cache=True)
def _take(
    load: np.ndarray,
    grazed: np.ndarray,
    prey_left: np.ndarray,
    tally: np.ndarray,
    i: int,
    k: int,
    amount: float,
) -> None:
    """Robot i removes ``amount`` > 0 from patch k."""
    load[i] += amount
    prey_left[k] -= amount
    tally[T_REMOVED] += amount
    tally[T_GRAZE_STEPS] += 1.0
    grazed[i] = True


@njit(inline="always", cache=True)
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
    """Serve the robots ``items[a:b]`` settled on patch k (index order), in share order, until empty.

    With graze.share = "random" the list is sorted in place by the robots' draws (ties by
    index), served, and sorted back into index order, which bin_inviters relies on. Nothing is
    allocated here: an allocation's error path would keep Numba's references to the arrays
    of the graze stage in every step.
    """
    if p.share_random:
        _insertion_sort(items, a, b, key, uint64(step), True)
    for q in range(a, b):
        i = items[q]
        want = min(p.graze_rate, p.capacity - load[i], prey_left[k])
        if want > 0.0:
            _take(load, grazed, prey_left, tally, i, k, want)
    if p.share_random:
        _insertion_sort(items, a, b, key, uint64(step), False)


@njit(inline="always", cache=True)
def _insertion_sort(items: np.ndarray, a: int, b: int, key: uint64, step: uint64, by_draw: bool):
    """Sort items[a:b] in place, stably, by each robot's share draw, or by robot index.

    The robots sharing a patch are few; the draws are recomputed rather than stored.
    """
    for c in range(a + 1, b):
        i = items[c]
        v = uniform(key, step, i, STREAM_SHARE) if by_draw else float(i)
        e = c
        while e > a:
            j = items[e - 1]
            w = uniform(key, step, j, STREAM_SHARE) if by_draw else float(j)
            if w <= v:
                break
            items[e] = j
            e -= 1
        items[e] = i


@njit(inline="always", cache=True, error_model="numpy")
def emotions_and_invites(
    p: Params,
    lo: int,
    hi: int,
    behaviour: np.ndarray,
    grazed: np.ndarray,
    hunger: np.ndarray,
    loneliness: np.ndarray,
    inviting: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    patch: np.ndarray,
    near_start: np.ndarray,
    near_items: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
) -> None:
    """Stages 4 and 5 for robots lo..hi-1: hunger and loneliness, then the invite decision.

    "Increase or decrease H ... depending on whether a robot has grazed prey in the current
    time step or not." "Increase or decrease L ... depending on whether a grazing robot is
    within a certain proximity of other grazing robots. Keep increasing L when the robot is
    not grazing in the current time step." Both stay in [1, 100]. Shut-down robots no longer
    update. Company is looked for among the robots that grazed on patch[i] or on a patch near
    it (State.near_*: centres within company_radius + 2 radii).

    Then a robot that grazed this step and is not full invites when its emotional state (with
    this step's H and L) is one of its heuristic's. (One loop for both: robot i's decision
    reads only its own entries, and the update reads no entry that the loop writes.)
    """
    c2 = p.company_radius * p.company_radius
    count = p.company_count
    h_up, h_down = p.hunger_up, p.hunger_down
    l_up, l_down = p.loneliness_up, p.loneliness_down
    mask = p.invite_mask
    high, h_thr, l_thr = p.boundary_high, p.hunger_threshold, p.loneliness_threshold
    for i in range(uint64(lo), uint64(hi)):  # unsigned: see ROBOT_LOOPS
        b = behaviour[i]
        if b == SHUT_DOWN:
            inviting[i] = False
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
        h = min(100.0, max(1.0, h))
        lv = min(100.0, max(1.0, lv))
        hunger[i] = h
        loneliness[i] = lv
        inv = False
        if grazed[i] and b == GRAZING:
            inv = (mask >> emotional_state(high, h_thr, l_thr, h, lv)) & 1 == 1
        inviting[i] = inv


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
            if uint64(j) != i and grazed[j]:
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


@njit(inline="always", cache=True, error_model="numpy")
def tally_invites(
    p: Params,
    inviting: np.ndarray,
    tally: np.ndarray,
    graze_start: np.ndarray,
    graze_items: np.ndarray,
) -> None:
    """The invites of this step, counted among the robots settled on a patch (only they invite)."""
    n_inv = 0
    for q in range(graze_start[graze_start.shape[0] - 1]):
        if inviting[graze_items[q]]:
            n_inv += 1
    tally[T_INVITERS] = n_inv
    tally[T_INVITE_STEPS] += n_inv


@njit(cache=True)
def _snapshot(s: State, rec: tuple, t: int) -> None:
    """Row t of a record: the robots' and the patches' state (explicit loops compile fast)."""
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
    for i in range(s.x.shape[0]):
        rx[t, i] = s.x[i]
        ry[t, i] = s.y[i]
        rb[t, i] = s.behaviour[i]
        rinv[t, i] = s.inviting[i]
        rh[t, i] = s.hunger[i]
        rl[t, i] = s.loneliness[i]
        rload[t, i] = s.load[i]
    for k in range(s.prey_left.shape[0]):
        rprey[t, k] = s.prey_left[k]


# --------------------------------------------------------------------------- the step, generated

#: The stages of a step, in order.
STEP = (
    bin_inviters,
    mark_inviter_cells,
    listen,
    lose_signal,
    move,
    detect,
    graze,
    emotions_and_invites,
    tally_invites,
)
#: Stages in which robot i writes only its own entries and reads only entries that the stage
#: does not write: swarm_step splits them over the threads in chunks of robots.
PER_ROBOT = (listen, lose_signal, move, detect, mark_grazers, emotions_and_invites)
#: Stages that swarm_step replaces by others: graze's marking of the robots it serves is a
#: pass over every robot (most of graze at 1e6 robots), which mark_grazers does in chunks over
#: the threads. (In step the marking stays inside graze: as a stage of its own it brought
#: Numba's reference counts of the arrays back into every step, 48 -> 275 ns fixed cost.)
SWARM = {graze: (mark_grazers, graze_marked)}
#: Stages that run only when a condition holds, tested by the caller: a stage that returns
#: early keeps Numba's references to its arrays, an atomic operation each, in every step.
WHEN = {
    bin_inviters: "tally[T_INVITERS] > 0",
    mark_inviter_cells: "tally[T_INVITERS] > 0",
    listen: "tally[T_INVITERS] > 0",
    lose_signal: "tally[T_INVITERS] == 0 and not p.commit",
}


# KEY_BITS: the functions that Python may call with a run's key (initial_state, step,
# swarm_step) take it as uint64 first. Numba types a Python int below 2**63 as int64, and the
# hash computed on an int64 key gave other, wrong draws without an error (prey centres only in
# the left half of the field); np.uint64(run_key(...)) was the caller's burden until then
# (engine/chipmunk.py, the tests).

#: Parameters a stage may take besides State fields (``lo``, ``hi``: its robots).
STAGE_ARGUMENTS = ("p", "key", "t", "lo", "hi")


def _call(stage, lo: str, hi: str) -> str:
    """The call of a stage: each parameter is a State field's local of the same name."""
    names = list(inspect.signature(stage.py_func).parameters)
    unknown = [n for n in names if n not in State._fields and n not in STAGE_ARGUMENTS]
    if unknown:
        raise TypeError(
            f"stage {stage.__name__}: parameters {unknown} are neither State fields nor one "
            f"of {STAGE_ARGUMENTS}"
        )
    args = [{"lo": lo, "hi": hi}.get(name, name) for name in names]
    return f"{stage.__name__}({', '.join(args)})"


def _lines(indent: str, parallel: bool) -> str:
    """The stages of one step as source lines (PER_ROBOT stages in chunks when parallel)."""
    out = ""
    stages = [r for st in STEP for r in (SWARM.get(st, (st,)) if parallel else (st,))]
    for st in stages:
        pad = indent
        if st in WHEN:
            out += f"{pad}if {WHEN[st]}:\n"
            pad += "    "
        if parallel and st in PER_ROBOT:
            out += f"{pad}for c in prange(chunks):\n"
            out += f"{pad}    {_call(st, 'c * n // chunks', '(c + 1) * n // chunks')}\n"
        else:
            out += f"{pad}{_call(st, '0', 'n')}\n"
    return out


def _run(name: str, unpack: str, seq: str, record: bool) -> str:
    """A whole run; with ``record``, also the state before the first step and after each."""
    rec = ", rec" if record else ""
    out = (
        f"def {name}(p, seed, run, curve{rec}):\n"
        '    """One whole run; fills curve[t] with the prey units removed after step t+1 and\n'
        + (
            "    returns the tallies; rec receives the state before the first step and after"
            ' each."""\n'
            if record
            else '    returns the tallies."""\n'
        )
        + "    key = run_key(seed, run)\n"
        "    s = initial_state(p, key)\n" + unpack + "    n = p.robots\n"
        "    half = 0.5 * p.patch_content.sum()\n"
        "    steps_to_half = -1.0\n"
    )
    if record:
        out += "    _snapshot(s, rec, 0)\n    rec[8][0] = prey_x\n    rec[9][0] = prey_y\n"
    out += (
        "    for t in range(p.steps):\n" + seq + "        curve[t] = tally[T_REMOVED]\n"
        "        if steps_to_half < 0 and tally[T_REMOVED] >= half:\n"
        "            steps_to_half = t + 1.0\n"
    )
    if record:
        out += "        _snapshot(s, rec, t + 1)\n"
    return out + "    return _tallies(tally, steps_to_half)\n"


def _generate() -> str:
    unpack = f"    {', '.join(State._fields)} = s\n"
    one = _lines("    ", parallel=False)
    seq = _lines("        ", parallel=False)
    par = _lines("    ", parallel=True)
    return (
        "def step(p, s, key, t):\n"
        '    """One time step t (0-based) of one run, in place (key: see KEY_BITS)."""\n'
        "    key = uint64(key)\n"
        + unpack
        + "    n = p.robots\n"
        + one
        + "\n\n"
        + _run("simulate_run", unpack, seq, record=False)
        + "\n\n"
        + _run("record_run", unpack, seq, record=True)
        + "\n\n"
        "def swarm_step(p, s, key, t, chunks):\n"
        '    """One time step of one big swarm: the PER_ROBOT stages split in chunks over the\n'
        "    threads, the others sequential (SWARM: graze as mark_grazers and graze_marked); the\n"
        '    same result as step."""\n'
        "    key = uint64(key)\n" + unpack + "    n = p.robots\n" + par
    )


#: The source of the generated callers (for the reader: print it).
GENERATED = _generate()


# The callers are compiled from GENERATED with this file as their source file, so that Numba
# caches them beside the stages and drops the cache when this file changes.
_CALLERS: dict = {}
exec(compile(GENERATED, __file__, "exec"), globals(), _CALLERS)  # noqa: S102


@njit(cache=True)
def _tallies(tally: np.ndarray, steps_to_half: float) -> np.ndarray:
    out = np.empty(5)
    out[0] = tally[T_REMOVED]
    out[1] = tally[T_INVITE_STEPS]
    out[2] = tally[T_GRAZE_STEPS]
    out[3] = tally[T_FULL]
    out[4] = steps_to_half
    return out


step = njit(cache=True, error_model="numpy")(_CALLERS["step"])
simulate_run = njit(cache=True, error_model="numpy")(_CALLERS["simulate_run"])
record_run = njit(cache=True, error_model="numpy")(_CALLERS["record_run"])
swarm_step = njit(cache=True, parallel=True, error_model="numpy")(_CALLERS["swarm_step"])


@njit(parallel=True, cache=True)
def simulate_runs(p: Params, seed: int, runs: np.ndarray, curves: np.ndarray) -> np.ndarray:
    """Many runs in parallel: row q of the result is run ``runs[q]``'s tallies."""
    out = np.empty((runs.shape[0], 5))
    for q in prange(runs.shape[0]):
        tallies = simulate_run(p, seed, runs[q], curves[q])
        for c in range(5):
            out[q, c] = tallies[c]
    return out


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
    return _tallies(s.tally, steps_to_half)

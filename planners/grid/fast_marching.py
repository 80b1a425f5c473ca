"""``fast_marching``: the static objective's value function by the fast marching method, and its descent.

The static objective J = integral of c(q(s)) ds over joint-space arc length is a weighted
geodesic distance, so its value function from the goal, u(q) = min over valid paths q -> goal
of J, solves the eikonal equation |grad u| = c(q) in the valid region, u = 0 at the goal.
scikit-fmm's scheme (``skfmm.travel_time``, speed 1 / c, first- or second-order upwind stencil)
solves it on the joint grid q_lo + k h; invalid configurations are masked out, so the front
never enters them. The march runs compiled (:mod:`planners.grid.fmm_kernel`, the same floats as
scikit-fmm, bit for bit, tested against it; on thesis-lift's whole 2 deg grid 0.51 s against
scikit-fmm's 1.68 s, and the whole plan 0.49 s against 1.70 s with ``engine = "scikit-fmm"``);
``engine = "scikit-fmm"`` runs scikit-fmm itself. Unlike a lattice search, whose value converges to the lattice metric's
optimum (a few percent above the continuous one, the stencil's distortion), u converges to
the continuous optimum as h -> 0 (first order near kinks and masks, second order where u is
smooth).

Source. The goal is generally between grid nodes, so the zero contour is the sphere
||q - goal|| = r0 (r0 = h, enough for a node inside it for n <= 3; larger for n > 3), given as
the signed distance phi = ||q - goal|| - r0; u is approximated by travel_time + c(goal) r0.

Zero rates. c is zero where every static torque vanishes (the arm hanging straight down,
length weight 0), where the speed 1 / c is infinite; c is floored at ``RATE_FLOOR`` x max c,
which changes any path's cost by at most that floor times its length (reported in the stats;
a smaller floor, 1e-9, made scikit-fmm leave the start's node unreached on two-link at 2 deg).

Nodes. Validity and rate of every node come from the problem's batched functions (torques and
clearances once per node), in chunks on the lattice build's threads (:func:`evaluate_nodes`).

Early stop. Fast marching freezes nodes in increasing order of u and never changes a frozen
value, and the path needs u only below about u(start). The compiled march stops as soon as the
start's cell corners and the nodes up to two beyond them (6^n nodes, ``WATCH_CELLS``) are frozen:
the values the descent's first steps read, every frozen one the unbounded run's (thesis-lift at
2 deg: 71 % of the grid frozen; with one node beyond, two-link's descent read unfrozen nodes at
2, 3 and 5 deg and every plan ran twice). With scikit-fmm, on grids of at least ``BAND_MIN_NODES`` nodes
the planner first finds a cheap valid path (``dijkstra`` at ``BOUND_COARSENING`` x the
spacing; its exact cost U is at least the optimum, and u(start) lies a few per cent above the
optimum) and stops scikit-fmm's front once it passes B = ``BAND_FACTOR`` x U plus
``BAND_START_CELLS`` sqrt(n) h c(start), the start's neighbourhood the descent reads (its
``narrow`` option): every node below B gets exactly the unbounded run's value. Either way, if the descent
reads a valid node the band left at inf (or the start's cell is unreached), and that node's
connected component of valid nodes holds a frozen one (else the front never gets there, band
or not), the planner reruns without the band; so the band changes the time only, never
u(start) or the path (``narrow_band = false`` turns it off; ``stats["narrow_band_rerun"]``
says when it was rerun). It saves the 10-20 % of the grid above B on the shipped scenarios
(their start hangs low, so most of the grid lies below u(start)); the compiled early stop saves 20-38 %.

Two fronts. On grids of ``BIDIRECTIONAL_MIN_NODES`` and more (``search_direction``), the planner marches
from both ends at once on two cores (:func:`march_both`): u_goal and u_start (the value to the start), each
front stopped at its bound, the bounds a split of the optimum estimated on the grid ``BOUND_COARSENING``
times coarser (:func:`meeting_bands`); the path descends u_start and u_goal from the node of least
u_start + u_goal, so it passes through that node. Each front freezes about half the nodes of the one-sided
march (2 deg: heavy-lift 0.82 and 0.79 M against 1.50 M, thesis-lift 0.81 and 0.77 M against 1.48 M), and
their wall time is that of the larger (the two marches alone, interleaved, best of 6: heavy-lift 0.22 s
against 0.35 s one-sided, shelf 0.21 against 0.26 s). ``stats["u_start"]`` is then the meeting value, whose
error is the two sources' (about twice the one-sided value's on the constant-rate test), so
:func:`benchmarks.optimum.estimate_optimum` extrapolates the one-sided values (``search_direction =
"forward"``). If the fronts do not meet, or a descent from the best four meeting nodes fails, the planner
marches one-sided (``stats["bidirectional_fallback"]`` says why). "auto" marches from both ends only where
the coarse fields predict a gain (the one-sided march covering most of the grid, the larger front at most
``BIDIRECTIONAL_MAX_SHARE`` of it): on 15 generated lift-3r, shelf-3r and clutter-3r problems at 2 deg the
two fronts were no faster than the one-sided march (1.00-1.08x, geometric mean), since two marches at once
each ran 1.2-1.5x slower than alone on this VM and the meeting scan then cost 30-40 ms (over the whole
grid; now over the nodes both fronts froze: 9 ms on heavy-lift).

Path. From the start, steps of ``step_fraction`` x h against the gradient of u (second-order
Runge-Kutta on the normalised field), the gradient being interpolated (multilinear) from
finite differences over valid nodes only (one-sided next to a mask), computed only where the
descent goes (:mod:`planners.grid.fmm_descent`, compiled). The descent stops within
1.5 h of the goal, or when it stalls within 4 h of it: the source's neighbourhood, where
scikit-fmm's gradient is poorest (two-link at 6 deg oscillated there); a step there that does
not lower u is halved up to 5 times (far from the goal u can be flat where c ~ 0, so no such
test); anywhere, a step into a cell with no finite corner (into an obstacle, where no gradient
is defined) is halved likewise. If the descent still meets no gradient, the node descent below
takes over (``stats["gradient_failed"]``). It is joined to the goal by a straight segment, so
the path starts and ends exactly at the start and goal. The path is then checked with ``problem.path_valid``.

Corner cuts. The optimum hugs the boundary of the valid set where it wraps around an obstacle,
and between nodes the interpolated path can cut that corner by millimetres (shelf at 2 deg:
link 3 up to 4.5 mm into the board over 6 of 444 segments). Such a path is repaired locally
(:func:`planners.grid.path_repair.repair_path`: the points of the rejected segments are pushed
sideways out of the invalid set along the gradient of the validity margin, rejected segments
get pushed midpoints, until every segment is certified), keeping fast marching's accuracy
(shelf 2 deg: the repaired path +0.56 % above the continuous optimum's earlier estimate, 6308.3,
-0.10 % after relaxation; the node descent it replaces was +20 %). Only when the
repair gives up does the planner fall back to a descent from node to neighbouring node of
least u, each move checked (:func:`descend_on_nodes`, ``stats["descent"] = "nodes"``).

Relaxation. Last, ``relax_rounds`` rounds of a checked elastic band
(:func:`planners.grid.path_repair.relax_path`) move interior points against the gradient of
their two segments' exact cost, keeping a move only when it lowers that cost and both
segments stay certified: the cost never rises (2 deg, 10 rounds, against the continuous optimum:
thesis-lift +0.31 % -> +0.19 %, heavy-lift +0.07 % -> +0.02 %, two-link +0.08 % -> +0.02 %;
it converges slowly, by diffusion: shelf at 3 deg +3.2 % -> +1.8 %, +0.04 % after 100 rounds).
Every kept move puts two certified segments in place of two, so the relaxed path is certified
as the descended one was, without a second check of the whole path (the rounds run in one compiled
loop with the stock check: two-link at 2 deg, 2.5 -> 0.7 ms). The returned path is costed by the
exact closed form (``problem.path_static_cost_exact``); its status is exact only when it is
certified valid.
``stats["u_start"]`` stays the value of the grid, unchanged by repair and relaxation.

Known limits of scikit-fmm's scheme, the compiled kernel's too (scikit-fmm issues 18, 28, 37, 80):
order 2 can fail ("Unreachable voxel") on rough speed fields (the planner then reruns order 1
and says so in the stats); order 1 takes a negative discriminant as zero; the value is least
accurate right at the source (hence the straight join); the upwind stencil uses axis neighbours
only, so a passage only one node wide diagonally is closed to the front.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.base import Budget, Plan, Planner, PlannerOptions, PlanStatus, register_planner
from planners.grid.lattice import NODE_CHUNK, build_threads, check_grid_memory, lattice_shape, map_chunks, range_configs
from planners.grid.path_repair import relax_path, repair_path, supports_repair
from planners.grid.threads import cores, shared_pool
from planners.problem import Problem

BAND_FACTOR = 1.05  # narrow band = this x the cost of a valid coarse path (see _path_bound) ...
BAND_START_CELLS = 4.0  # ... + this x sqrt(n) h c(start): the start's neighbourhood the descent reads
BAND_MIN_NODES = 200_000
SEARCH_DIRECTIONS = ("auto", "forward", "bidirectional")  # the march from the goal, or from both ends at once
# "auto" marches from both ends from this many grid nodes on: on coarser grids the split from the coarse
# fields (BOUND_COARSENING x the spacing) is too rough to pay (shelf at 4 deg: one front 190 k nodes, the
# one-sided march 157 k)
BIDIRECTIONAL_MIN_NODES = 1_000_000
# "auto" marches from both ends only where the coarse grid predicts a gain: the one-sided march would freeze at
# least BIDIRECTIONAL_MIN_ONE_SIDED of the grid, and the larger front at most BIDIRECTIONAL_MAX_SHARE of the
# one-sided march's nodes. Calibrated on 15 lift-3r, shelf-3r and clutter-3r problems and the shipped scenes
# at 2 deg: elsewhere the two fronts were no faster (geometric mean 1.00-1.08 x the one-sided march; two
# marches at once ran 1.2-1.5x slower each on this VM than alone, and the meeting scan then cost 30-40 ms, 9 ms now)
BIDIRECTIONAL_MIN_ONE_SIDED = 0.6
BIDIRECTIONAL_MAX_SHARE = 0.6
MEET_SLACK_CELLS = 1.5  # a meeting node's values lie this many cells' cost (sqrt(n) h c) below its bands
MEET_EXCESS = 0.02  # the two fronts' bounds add up to this much over the coarse fields' least sum
MEET_CANDIDATES = 16  # best meeting nodes kept ...
MEET_TRIES = 4  # ... and tried in turn when a descent from one fails
ENGINES = ("compiled", "scikit-fmm")  # the march: planners.grid.fmm_kernel, or skfmm.travel_time itself
WATCH_CELLS = 2  # the compiled early stop waits for the start's cell corners and this many nodes beyond, per axis
BOUND_COARSENING = 5  # the bound's lattice spacing / the grid's
RELAX_STEP = 0.125  # relax_path's largest move, in grid spacings
RATE_FLOOR = 1e-6  # relative to max c: speed = 1 / max(c, RATE_FLOOR * max c)
# bytes per grid node: valid, rate/speed, phi (+mask), travel time (+mask) and scikit-fmm's own
# arrays (flags, heap index, distance), measured ~ 60 B on this version; the compiled kernel's padded
# phi, speed, t, sign, flag, heap index and entry, the copy out: ~ 60 B; gradients (n x 8 B)
FMM_BYTES_PER_NODE = 64


@dataclass(frozen=True)
class FastMarchingOptions(PlannerOptions):
    """Options of ``fast_marching``.

    Attributes:
        resolution_deg: grid spacing h on every joint, degrees (> 0).
        order: 1 or 2, the order of scikit-fmm's upwind stencil.
        step_fraction: descent step as a fraction of h (0 < f <= 1). 1 (from 0.5): with the relaxation
            after it, the path of steps of h cost less than that of steps of h / 2 on all of 50
            generated lift-3r, shelf-3r and clutter-3r problems at 3 deg (median -0.11 %, up to
            -2.2 %) and on the four shipped scenarios at 2 deg, in 5 % less time (the relaxation's
            moves of h / 8 straighten fewer points further in its 10 rounds).
        relax_rounds: rounds of :func:`planners.grid.path_repair.relax_path` on the descended
            path (each move checked, the cost never rises); 0: the descended path as it is.
        narrow_band: stop the front early, the value at the start and the path unchanged (see
            :func:`value_function`): the compiled engine once the start's neighbourhood is frozen,
            scikit-fmm at a valid coarse path's cost; False: the whole grid.
        engine: "compiled" (:mod:`planners.grid.fmm_kernel`, scikit-fmm's scheme, equal to it value
            for value) or "scikit-fmm" (``skfmm.travel_time`` itself).
        search_direction: "forward" (u from the goal, descended from the start), "bidirectional" (u
            from both ends at once on two cores, each front to its share of the optimum's coarse
            estimate, the path through the best meeting node; see :func:`march_both`) or "auto"
            (bidirectional with the compiled engine and the band, on grids of
            ``BIDIRECTIONAL_MIN_NODES`` and more, on two cores or more, where the coarse grid predicts a
            gain: see ``BIDIRECTIONAL_MAX_SHARE``; forward otherwise).
    """

    resolution_deg: float = 3.0
    order: int = 2
    step_fraction: float = 1.0
    relax_rounds: int = 10
    narrow_band: bool = True
    engine: str = "compiled"
    search_direction: str = "auto"

    def __post_init__(self) -> None:
        r = self.resolution_deg
        if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(r) or r <= 0:
            raise ValueError(f"resolution_deg must be a positive number of degrees, got {r!r}")
        if self.order not in (1, 2) or isinstance(self.order, bool):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        f = self.step_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not (0 < f <= 1):
            raise ValueError(f"step_fraction must be in (0, 1], got {f!r}")
        r = self.relax_rounds
        if isinstance(r, bool) or not isinstance(r, int) or r < 0:
            raise ValueError(f"relax_rounds must be a whole number >= 0, got {r!r}")
        if not isinstance(self.narrow_band, bool):
            raise ValueError(f"narrow_band must be true or false, got {self.narrow_band!r}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.search_direction not in SEARCH_DIRECTIONS:
            raise ValueError(f"search_direction must be one of {', '.join(SEARCH_DIRECTIONS)}, "
                             f"got {self.search_direction!r}")


@dataclass
class ValueField:
    """The value function of the static objective on the joint grid.

    Attributes:
        shape: nodes per axis; q_lo: (n,) rad, node k sits at q_lo + k h; h: spacing, rad.
        valid: (shape) bool node validity.
        u: (shape) float64 value to the goal, (N·m)^2·rad; inf where masked or unreached.
        order: the stencil order actually used (2 can fall back to 1).
        stats: seconds, floors, fallbacks.
        rate: (N,) node cost rates, (N·m)^2 (kept so that a rerun need not evaluate the nodes again).
    """

    shape: tuple[int, ...]
    q_lo: np.ndarray
    h: float
    valid: np.ndarray
    u: np.ndarray
    order: int
    stats: dict[str, Any] = field(default_factory=dict)
    rate: np.ndarray | None = field(default=None, repr=False)

    def value(self, q: np.ndarray) -> float:
        """u at a configuration by multilinear interpolation over the finite corners; inf if none."""
        corners, w = self._corners(q)
        vals = self.u[tuple(corners.T)]
        ok = np.isfinite(vals)
        if not np.any(ok):
            return float("inf")
        w = w + 1e-12  # on a face or a node only some corners weigh: let the others count if those are masked
        return float(np.sum(w[ok] * vals[ok]) / np.sum(w[ok]))

    def _corners(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.shape)
        m = np.asarray(self.shape)
        x = (np.asarray(q, float) - self.q_lo) / self.h
        k0 = np.clip(np.floor(x).astype(np.int64), 0, np.maximum(m - 2, 0))
        t = np.clip(x - k0, 0.0, 1.0)
        bits = _corner_bits(n)
        corners = np.minimum(k0 + bits, m - 1)
        w = np.prod(np.where(bits == 1, t, 1.0 - t), axis=1)
        return corners, w


@functools.cache
def _corner_bits(n: int) -> np.ndarray:
    """(2^n, n) int64: the offsets of a cell's corners, in C order."""
    bits = np.array(list(np.ndindex(*(2,) * n)), dtype=np.int64)
    bits.setflags(write=False)
    return bits


def evaluate_nodes(problem: Problem, shape: tuple[int, ...], q_lo: np.ndarray, h: float,
                   deadline: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validity (N,) bool and cost rate (N,) of every grid node; raises TimeoutError at the deadline.

    In chunks of ``NODE_CHUNK`` nodes, on the lattice build's threads (:func:`build_threads`, the
    process's shared pool, as the build's own node pass) for a plain :class:`Problem` (the torque
    kernel and numpy release the GIL; each chunk writes only its own slice, so the result does not
    depend on the threads).
    """
    N = int(np.prod(shape, dtype=np.int64))
    valid = np.zeros(N, dtype=bool)
    rate = np.zeros(N)
    own = type(problem).is_valid is Problem.is_valid and type(problem).static_cost_rate is Problem.static_cost_rate

    def chunk(a: int) -> None:
        if deadline is not None and time.perf_counter() > deadline:
            raise TimeoutError
        b = min(a + NODE_CHUNK, N)
        q = range_configs(a, b, shape, q_lo, h)
        if own:
            tau = problem.arm.static_torques(q)
            clear = problem.link_clearances(q, depth=False) if problem.obstacles else None
            valid[a:b] = problem.valid_from(q, tau, clear)
            rate[a:b] = problem.cost_rate_from(tau)
        else:
            valid[a:b] = problem.is_valid(q)
            rate[a:b] = problem.static_cost_rate(q)

    starts = range(0, N, NODE_CHUNK)
    threads = min(build_threads(), len(starts) // 2) if own else 1
    map_chunks(chunk, starts, threads)
    return valid, rate


def value_function(problem: Problem, resolution_rad: float, order: int = 2,
                   deadline: float | None = None, align_goal: bool = True, narrow: float = 0.0,
                   nodes: tuple[np.ndarray, np.ndarray] | None = None, engine: str = "compiled",
                   stop_at_start: bool = False, source: np.ndarray | None = None) -> ValueField:
    """u on the grid of spacing ``resolution_rad`` (see the module docstring). Raises ValueError if too large.

    ``engine``: "compiled" (:mod:`planners.grid.fmm_kernel`, scikit-fmm's scheme, equal to it value
    for value, about 3x faster on its own and without the masked-array passes around it) or
    "scikit-fmm" (``skfmm.travel_time`` itself).

    ``align_goal``: the grid is q_goal + k h (inside the bounds), so the source sits on a node and
    looks the same at every spacing; its error is then a smooth function of h, which Richardson's
    extrapolation needs (with nodes at q_min + k h the 4.5 / 3 / 2 deg values on thesis-lift were
    not monotone). False: nodes at q_min + k h, like the lattice.

    ``narrow``: a bound B on u, (N·m)^2·rad (0: none). The front stops once the smallest tentative
    value exceeds B (scikit-fmm's ``narrow`` band, on the travel time B - c(goal) r0):
    fast marching freezes nodes in increasing order of u and never changes a frozen value,
    so every node with u <= B gets exactly the value of the unbounded run, and the others are
    left inf. What a caller reads below B is therefore unchanged; a *valid* node with u = inf
    it reads may be one the band cut off (``descend`` counts those, the planner then reruns
    without the band).

    ``stop_at_start`` (compiled engine): the front stops as soon as the valid nodes of the box of
    the start's cell corners and ``WATCH_CELLS`` nodes beyond them (6^n nodes: what the descent's
    first steps read) are frozen; as with ``narrow``, every frozen value is the unbounded run's.
    ``stats["narrow_band"]`` is then the last frozen value.

    ``nodes``: (valid (N,) bool, rate (N,)) of this grid from an earlier call (same problem,
    spacing and alignment), instead of evaluating them again.

    ``source``: (n,) rad, the point u is the value to (default the goal: u = 0 there); the grid stays
    aligned to the goal, so fields to different sources share their nodes (the bidirectional march).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    t0 = time.perf_counter()
    h = float(resolution_rad)
    goal = np.asarray(problem.goal, float)
    q_lo, shape = grid_of(problem, h, align_goal)
    check_grid_memory(shape, FMM_BYTES_PER_NODE + 8 * len(shape), "fast marching grid")
    valid, rate = nodes if nodes is not None else evaluate_nodes(problem, shape, q_lo, h, deadline)
    t_nodes = time.perf_counter() - t0
    n = len(shape)
    r0 = source_radius(h, n)
    vmask = valid.reshape(shape)
    cmax = float(rate[valid].max()) if valid.any() else 1.0
    floor = RATE_FLOOR * cmax if cmax > 0 else 1.0
    used = int(order)
    fallback = ""
    src = goal if source is None else np.asarray(source, float)
    c_goal = float(problem.static_cost_rate(src))
    band = max(float(narrow) - c_goal * r0, 0.0) if narrow and narrow > 0 else 0.0
    if narrow and narrow > 0 and band == 0.0:
        band = 1e-300  # a bound below the source's own value: only the source's neighbours
    extra: dict[str, Any] = {}
    if engine == "compiled":
        from planners.grid import fmm_kernel as fk

        watch = _start_box(problem, shape, q_lo, h) if stop_at_start else None
        t, status, kst = fk.point_source_march(valid, rate, shape, q_lo, h, src, r0, floor, used, band, watch)
        if status != fk.OK and used == 2 and status != fk.NO_SOURCE:
            fallback = fk.STATUS_TEXT[status]
            used = 1
            t, status, kst = fk.point_source_march(valid, rate, shape, q_lo, h, src, r0, floor, 1, band, watch)
        if status == fk.NO_SOURCE:
            raise ValueError(f"fast marching: {fk.STATUS_TEXT[status]} (the goal's neighbours are all invalid)")
        if status != fk.OK:
            raise RuntimeError(f"fast marching failed: {fk.STATUS_TEXT[status]}")
        u = t
        extra["frozen_nodes"] = int(kst[0])
        if watch is not None:
            fin = np.isfinite(u)
            narrow = float(u[fin].max()) + c_goal * r0 if fin.any() else 0.0
    else:
        import skfmm

        d2 = _distance2(q_lo, h, [0] * n, list(shape), src)
        phi = np.sqrt(d2, out=d2)
        phi -= r0
        speed = 1.0 / np.maximum(rate.reshape(shape), floor)
        speed[~vmask] = 1.0  # masked anyway; keeps the array finite
        phi_m = np.ma.MaskedArray(phi, mask=~vmask)
        try:
            t = skfmm.travel_time(phi_m, speed, dx=h, order=used, narrow=band)
        except (RuntimeError, ValueError) as exc:
            if used == 1:
                raise
            fallback = str(exc)
            used = 1
            t = skfmm.travel_time(phi_m, speed, dx=h, order=1, narrow=band)
        del phi, phi_m, speed
        u = np.ma.filled(t, np.inf) if np.ma.isMaskedArray(t) else np.asarray(t)
        u = np.asarray(u, dtype=np.float64)
        u[~np.isfinite(u) | ~vmask] = np.inf
    u += c_goal * r0  # inf stays inf
    stats = {"fmm_time_s": time.perf_counter() - t0 - t_nodes, "node_time_s": t_nodes,
             "grid_nodes": int(valid.size), "grid_shape": list(shape), "valid_fraction": float(valid.mean()),
             "source_radius_rad": r0, "rate_floor": floor, "order_used": used, "engine": engine,
             "narrow_band": float(narrow) if narrow and narrow > 0 else 0.0, **extra}
    if fallback:
        stats["order_fallback"] = f"order 2 failed ({fallback}); order 1 used"
    return ValueField(shape=tuple(shape), q_lo=q_lo, h=h, valid=vmask, u=u, order=used, stats=stats, rate=rate)


def source_radius(h: float, n: int) -> float:
    """r0, rad: the radius of the source's sphere on a grid of spacing h in n dimensions (see the module docstring)."""
    return h * max(1.0, 0.5 * math.sqrt(n) * 1.01)


def has_source(valid: np.ndarray, q_lo: np.ndarray, h: float, point: np.ndarray) -> bool:
    """Whether a march from ``point`` has a source on this grid: a valid node on its sphere (phi = 0), or
    two valid axis neighbours on either side of it (the compiled kernel's and scikit-fmm's rule), checked
    on the box of nodes around the sphere. ``valid``: (shape) bool."""
    shape = valid.shape
    n = len(shape)
    r0 = source_radius(h, n)
    x = (np.asarray(point, float) - q_lo) / h
    reach = math.ceil(r0 / h) + 2
    lo = [max(math.floor(x[a]) - reach, 0) for a in range(n)]
    hi = [min(math.floor(x[a]) + reach + 2, shape[a]) for a in range(n)]
    if any(b <= a for a, b in zip(lo, hi, strict=True)):
        return False
    phi = np.sqrt(_distance2(q_lo, h, lo, hi, point)) - r0
    ok = valid[tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))]
    if np.any(ok & (phi == 0)):
        return True
    for a in range(n):
        i = [slice(None)] * n
        j = [slice(None)] * n
        i[a], j[a] = slice(0, -1), slice(1, None)
        i, j = tuple(i), tuple(j)
        if np.any(ok[i] & ok[j] & (phi[i] * phi[j] < 0)):
            return True
    return False


def _distance2(q_lo: np.ndarray, h: float, lo: list[int], hi: list[int], point: np.ndarray) -> np.ndarray:
    """||q - point||^2 over the nodes lo <= k < hi (per axis) of the grid q_lo + k h, summed over the axes in
    order (as scikit-fmm's phi was built: the same floats)."""
    n = len(lo)
    d2 = np.zeros(tuple(b - a for a, b in zip(lo, hi, strict=True)))
    for a in range(n):
        sh = [1] * n
        sh[a] = hi[a] - lo[a]
        d2 += ((q_lo[a] + np.arange(lo[a], hi[a]) * h - point[a]) ** 2).reshape(sh)
    return d2


def grid_of(problem: Problem, h: float, align_goal: bool = True) -> tuple[np.ndarray, tuple[int, ...]]:
    """(q_lo (n,) rad, shape): the grid of spacing h (rad) :func:`value_function` marches on."""
    qmin, qmax, goal = (np.asarray(x, float) for x in (problem.q_min, problem.q_max, problem.goal))
    q_lo = goal - np.floor((goal - qmin) / h + 1e-9) * h if align_goal else qmin.copy()
    return q_lo, lattice_shape(q_lo, qmax, h)


def _start_box(problem: Problem, shape: tuple[int, ...], q_lo: np.ndarray, h: float) -> np.ndarray:
    """Flat indices of the nodes within ``WATCH_CELLS`` of the start's cell (its corners included)."""
    flat = np.zeros(1, np.int64)
    stride = 1
    for a in range(len(shape) - 1, -1, -1):  # C order: the last axis varies fastest
        k = min(max(math.floor((float(problem.start[a]) - float(q_lo[a])) / h), 0), max(shape[a] - 2, 0))
        ax = np.arange(max(k - WATCH_CELLS, 0), min(k + 2 + WATCH_CELLS, shape[a]), dtype=np.int64) * stride
        flat = (ax[:, None] + flat[None, :]).reshape(-1)
        stride *= shape[a]
    return flat


def descend(problem: Problem, field_: ValueField, step_fraction: float = FastMarchingOptions.step_fraction,
            deadline: float | None = None, reached: np.ndarray | None = None,
            ends: tuple[np.ndarray, np.ndarray] | None = None, u0: float | None = None
            ) -> tuple[np.ndarray | None, str]:
    """The path from the start down u to the goal, (k, n) rad, or (None, reason); ``ends`` = (from, to)
    instead of (start, goal): to must be the field's source; ``u0``: u at the first end, if known.

    Compiled (:func:`planners.grid.fmm_descent.descend_kernel`): gradients are finite
    differences interpolated where the descent goes, not full-grid arrays. The number of
    touched valid nodes with u = inf goes to ``field_.stats["band_hits"]`` (see
    :func:`value_function`'s ``narrow``); ``reached`` (shape, bool): count only those among
    these nodes (default: every valid node).
    """
    from planners.grid.fmm_descent import NO_GRADIENT, REACHED, descend_kernel

    h = field_.h
    step = step_fraction * h
    start = np.asarray(problem.start if ends is None else ends[0], float).copy()
    goal = np.asarray(problem.goal if ends is None else ends[1], float)
    u0 = field_.value(start) if u0 is None else float(u0)
    length_bound = 4.0 * u0 / max(field_.stats.get("rate_floor", 1e-12), 1e-300)
    max_steps = int(min(length_bound / step, 50 * sum(field_.shape) / step_fraction)) + 10
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    pts = np.empty((max_steps + 2, len(field_.shape)))
    hits = np.zeros(1, dtype=np.int64)
    mask = field_.valid if reached is None else reached
    outcome, m = descend_kernel(field_.u.reshape(-1), mask.reshape(-1), np.asarray(field_.shape, np.int64),
                                np.asarray(field_.q_lo, float), float(h), start, goal, lo, hi, float(step),
                                max_steps, pts, hits)
    field_.stats["band_hits"] = int(hits[0])
    if deadline is not None and time.perf_counter() > deadline:
        return None, "time limit reached during the descent"
    if outcome == NO_GRADIENT:
        q = pts[m - 1]
        return None, f"the descent met no defined gradient at {np.round(np.rad2deg(q), 3).tolist()} deg"
    if outcome != REACHED:
        return None, f"the descent did not reach the goal within {max_steps} steps"
    return pts[:m].copy(), ""


def descend_on_nodes(problem: Problem, field_: ValueField, deadline: float | None = None
                     ) -> tuple[np.ndarray | None, str]:
    """The fallback path: from node to neighbouring node (3^n - 1 stencil) of least u, each move checked.

    Starts with a straight join from the start to its valid neighbour node of least u and ends
    with one to the goal; every move is a ``problem.motion_valid`` motion and lowers u, so it
    terminates. Coarser than the gradient path (zig-zags at the lattice's angles).
    """
    f = field_
    n = len(f.shape)
    m = np.asarray(f.shape)
    steps = np.array(list(np.ndindex(*(3,) * n)), dtype=np.int64) - 1
    steps = steps[np.any(steps != 0, axis=1)]
    goal = np.asarray(problem.goal, float)
    start = np.asarray(problem.start, float)
    corners, _ = f._corners(start)
    cand = [c for c in corners if np.isfinite(f.u[tuple(c)])
            and bool(problem.motion_valid(start, f.q_lo + c * f.h))]
    if not cand:
        return None, "no grid node next to the start can be joined to it by a valid motion"
    k = min(cand, key=lambda c: f.u[tuple(c)])
    pts = [start, f.q_lo + k * f.h]
    for it in range(int(np.prod(m))):
        if deadline is not None and it % 64 == 0 and time.perf_counter() > deadline:
            return None, "time limit reached during the descent"
        q = f.q_lo + k * f.h
        if np.linalg.norm(q - goal) <= 1.5 * f.h and bool(problem.motion_valid(q, goal)):
            break
        nb = k + steps
        inside = np.all((nb >= 0) & (nb < m), axis=1)
        nb = nb[inside]
        un = f.u[tuple(nb.T)]
        order = np.argsort(un)
        moved = False
        for i in order:
            if not (un[i] < f.u[tuple(k)]):
                break
            qn = f.q_lo + nb[i] * f.h
            if bool(problem.motion_valid(q, qn)):
                k = nb[i]
                pts.append(qn)
                moved = True
                break
        if not moved:
            return None, f"the node descent is stuck at {np.round(np.rad2deg(q), 3).tolist()} deg"
    pts.append(goal.copy())
    return np.asarray(pts), ""


@register_planner
class FastMarchingPlanner(Planner):
    """Fast marching on the joint grid (scikit-fmm), then steepest descent: converges to the continuous optimum.

    Not exact on a discretisation in the lattice sense: its cost approaches the continuous
    optimum of the static objective as the spacing shrinks (see the module docstring).
    """

    name = "fast_marching"
    Options = FastMarchingOptions

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        o = self.options
        t0 = time.perf_counter()
        deadline = budget.deadline(t0)
        h = float(np.deg2rad(o.resolution_deg))
        stats: dict[str, Any] = {}
        if use_bidirectional(problem, o):
            try:
                plan = _solve_bidirectional(problem, o, deadline, stats)
            except TimeoutError:
                return Plan(status=PlanStatus.TIMEOUT, stats=stats,
                            message=f"time limit ({budget.time_limit_s:g} s) reached while evaluating the grid")
            if plan is not None:
                return plan
            kept = ("bidirectional_fallback", "bidirectional_share", "bands_time_s")
            stats = {k: stats[k] for k in kept if k in stats}
        stats["search_direction"] = "forward"
        compiled = o.engine == "compiled"
        bound = _path_bound(problem, o, deadline, stats) if o.narrow_band and not compiled else math.inf
        # the descent reads nodes up to ~2 cells around its points, and u falls along it: the band must
        # also hold the start's neighbourhood, u(start) + about 2 sqrt(n) h c(start)
        narrow = 0.0
        if math.isfinite(bound):
            c_start = float(problem.static_cost_rate(np.asarray(problem.start, float)))
            narrow = BAND_FACTOR * bound + BAND_START_CELLS * math.sqrt(problem.n) * h * c_start
        stop = compiled and o.narrow_band  # the compiled march stops once the start's neighbourhood is frozen
        try:
            fld = value_function(problem, h, o.order, deadline, narrow=narrow, engine=o.engine, stop_at_start=stop)
        except TimeoutError:
            return Plan(status=PlanStatus.TIMEOUT, stats=stats,
                        message=f"time limit ({budget.time_limit_s:g} s) reached while evaluating the grid")
        stats.update({**fld.stats, "resolution_deg": float(o.resolution_deg), "order": o.order})
        t1 = time.perf_counter()
        u_start = fld.value(problem.start)
        path, why = (descend(problem, fld, o.step_fraction, deadline, u0=u_start) if np.isfinite(u_start)
                         else (None, ""))
        if (narrow or stop) and (not np.isfinite(u_start) or fld.stats.get("band_hits", 0) > 0):
            # a valid node the descent reads is inf: cut off by the band, or in a pocket the front never
            # reaches (no node of its connected component is frozen; inf in the unbounded run too)
            reach = _frozen_components(fld)
            if np.isfinite(u_start):
                path, why = descend(problem, fld, o.step_fraction, deadline, reached=reach)
                cut = fld.stats["band_hits"] > 0
            else:
                corners, _ = fld._corners(np.asarray(problem.start, float))
                cut = bool(np.any(reach[tuple(corners.T)]))
        else:
            cut = False
        if cut:
            stats["narrow_band_rerun"] = True
            try:
                fld = value_function(problem, h, o.order, deadline, nodes=(fld.valid.reshape(-1), fld.rate),
                                     engine=o.engine)
            except TimeoutError:
                return Plan(status=PlanStatus.TIMEOUT, stats=stats,
                            message=f"time limit ({budget.time_limit_s:g} s) reached while evaluating the grid")
            stats.update({**fld.stats, "fmm_time_s": stats["fmm_time_s"] + fld.stats["fmm_time_s"],
                          "node_time_s": stats["node_time_s"] + fld.stats["node_time_s"],
                          "narrow_band": stats["narrow_band"]})
            t1 = time.perf_counter()
            u_start = fld.value(problem.start)
            path, why = (descend(problem, fld, o.step_fraction, deadline, u0=u_start) if np.isfinite(u_start)
                         else (None, ""))
        stats["u_start"] = u_start
        if not np.isfinite(u_start):
            return Plan(status=PlanStatus.FAILED, stats=stats,
                        message=f"start and goal are not connected on the {o.resolution_deg:g} deg grid: "
                                "the front from the goal never reached the start's cell (u is infinite there)")
        stats["descent_time_s"] = time.perf_counter() - t1
        stats["band_hits"] = int(fld.stats.get("band_hits", 0))
        stats["repair_pushed"] = stats["repair_inserted"] = 0
        if path is None and "time limit" in why:
            return Plan(status=PlanStatus.TIMEOUT, stats=stats, message=why)
        if path is None:
            # the gradient led into a cell with no finite corner (inside an obstacle): the node descent
            stats["gradient_failed"] = why
            path, why2 = descend_on_nodes(problem, fld, deadline)
            stats["descent"] = "nodes"
            if path is None or not problem.path_valid(path):
                status = PlanStatus.TIMEOUT if "time limit" in why2 else PlanStatus.FAILED
                return Plan(status=status, stats=stats, message=f"{why}; the node descent: {why2 or 'invalid path'}")
        else:
            stats["descent"] = "gradient"
        if stats["descent"] == "gradient" and not problem.path_valid(path):
            # the interpolated gradient cut a corner of the valid set: repair it locally, else the node descent
            stats["gradient_path_cost"] = problem.path_static_cost_exact(path)
            rep = repair_path(problem, path) if supports_repair(problem) else None
            if rep is not None:
                stats["repair_pushed"], stats["repair_inserted"] = rep.pushed, rep.inserted
            if rep is not None and rep.path is not None:
                path = rep.path
            else:
                if rep is not None:
                    stats["repair_failed"] = rep.message
                path, why = descend_on_nodes(problem, fld, deadline)
                stats["descent"] = "nodes"
                if path is None or not problem.path_valid(path):
                    return Plan(status=PlanStatus.FAILED, stats=stats,
                                message="neither the gradient path (it cuts a corner of the valid set) nor the node "
                                        f"descent is a valid motion{': ' + why if why else ''}; "
                                        "try a finer resolution")
        return _relaxed_plan(problem, o, path, h, deadline, stats)


def use_bidirectional(problem: Problem, o: FastMarchingOptions) -> bool:
    """Whether the planner marches from both ends (``o.search_direction``, see :class:`FastMarchingOptions`):
    never with scikit-fmm, on one thread, or for a problem with its own validity or cost rate (the corner
    repair and the source check are the stock problem's; such problems march one-sided, as before); "auto"
    also needs the band and ``BIDIRECTIONAL_MIN_NODES`` grid nodes (the coarse grid then decides, see
    ``BIDIRECTIONAL_MAX_SHARE``)."""
    if o.search_direction == "forward" or o.engine != "compiled" or cores() < 2:
        return False
    if type(problem).is_valid is not Problem.is_valid or type(problem).static_cost_rate is not Problem.static_cost_rate:
        return False
    if o.search_direction == "bidirectional":
        return True
    _, shape = grid_of(problem, float(np.deg2rad(o.resolution_deg)))
    return o.narrow_band and int(np.prod(shape, dtype=np.int64)) >= BIDIRECTIONAL_MIN_NODES


@dataclass
class Meeting:
    """The two fields of :func:`march_both` and where they meet.

    Attributes:
        to_goal, to_start: the value functions to the goal and to the start (each frozen up to its bound).
        values: (k,) u_goal + u_start at the k best meeting nodes, (N·m)^2·rad, least first (empty: the
            fronts did not meet).
        nodes: (k, n) rad, those nodes: each has both values at least ``MEET_SLACK_CELLS`` cells' cost
            below their bounds (the descents read the cells around their points).
        bands: (B_start, B_goal), the fronts' bounds (:func:`meeting_bands`), (N·m)^2·rad.
        nodes_time_s: seconds to evaluate the grid's nodes (once, for both fronts).
    """

    to_goal: ValueField
    to_start: ValueField
    values: np.ndarray
    nodes: np.ndarray
    bands: tuple[float, float]
    nodes_time_s: float


@dataclass(frozen=True)
class Bands:
    """The fronts' bounds of :func:`march_both`, from the coarse fields (:func:`meeting_bands`).

    Attributes:
        start, goal: B_start, B_goal, (N·m)^2·rad.
        c_mid: the cost rate at the coarse meeting node, (N·m)^2.
        share: the larger front's nodes over the one-sided march's (both counted on the coarse grid):
            the predicted march time of the two fronts on two cores, relative to the one-sided march.
        one_sided: the one-sided march's share of the grid's nodes (coarse grid).
    """

    start: float
    goal: float
    c_mid: float
    share: float
    one_sided: float


def meeting_bands(problem: Problem, resolution_rad: float, order: int = 2,
                  deadline: float | None = None) -> Bands | None:
    """The bounds of the two fronts of :func:`march_both` (:class:`Bands`), or None when the coarse
    fields do not meet (start and goal not connected at that spacing, or an end without a source there).

    From the two value functions on the grid of ``BOUND_COARSENING`` x the spacing (each a whole march,
    a few ms): their least sum mu' estimates the optimum, and the split a mu' + (1 - a) mu' of
    T = (1 + ``MEET_EXCESS``) mu' that freezes the fewest nodes in the larger of the two fronts (counted
    on the coarse grid) gives B_start = a T + m, B_goal = (1 - a) T + m, m = (``MEET_SLACK_CELLS`` + 1/2)
    sqrt(n) h c_mid, c_mid the cost rate at the coarse meeting node. The split matters: a front from an
    end in a cheap basin (a start hanging low) covers most of the grid within half the optimum (shelf,
    2 deg: 1.03 M nodes at a = 1/2 against 0.64 M at a = 0.3; the one-sided march 1.14 M).
    """
    hc = BOUND_COARSENING * float(resolution_rad)
    qc, shc = grid_of(problem, hc)
    check_grid_memory(shc, 2 * (FMM_BYTES_PER_NODE + 8 * len(shc)), "coarse fast marching grid")
    nodes = evaluate_nodes(problem, shc, qc, hc, deadline)
    start = np.asarray(problem.start, float)
    try:
        fg = value_function(problem, hc, order, deadline, nodes=nodes)
        us = value_function(problem, hc, order, deadline, nodes=nodes, source=start).u.reshape(-1)
    except ValueError:
        return None
    ug = fg.u.reshape(-1)
    tot = ug + us
    k = int(np.argmin(tot))
    mu = float(tot[k])
    if not math.isfinite(mu):
        return None
    T = (1.0 + MEET_EXCESS) * mu
    s_sorted, g_sorted = np.sort(us[np.isfinite(us)]), np.sort(ug[np.isfinite(ug)])
    a = np.linspace(0.05, 0.95, 91)
    worst = np.maximum(np.searchsorted(s_sorted, a * T), np.searchsorted(g_sorted, (1.0 - a) * T))
    i = int(np.argmin(worst))
    best = float(a[i])
    one_sided = int(np.searchsorted(g_sorted, fg.value(start), side="right"))  # it stops at about u(start)
    c_mid = float(nodes[1][k])
    m = (MEET_SLACK_CELLS + 0.5) * math.sqrt(problem.n) * float(resolution_rad) * c_mid
    return Bands(start=best * T + m, goal=(1.0 - best) * T + m, c_mid=c_mid, share=float(worst[i]) / max(one_sided, 1),
                 one_sided=one_sided / ug.size)


def check_both_memory(problem: Problem, h: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """The grid of spacing h (:func:`grid_of`); raises :func:`check_grid_memory`'s ValueError when the two fronts'
    arrays (twice the one-sided march's) would pass the memory limit."""
    q_lo, shape = grid_of(problem, h)
    check_grid_memory(shape, 2 * (FMM_BYTES_PER_NODE + 8 * len(shape)), "bidirectional fast marching grid")
    return q_lo, shape


def march_both(problem: Problem, resolution_rad: float, order: int = 2,
               deadline: float | None = None, bands: Bands | None = None) -> Meeting | None:
    """The value functions to the goal and to the start at once, on two threads, each front stopped at its
    bound (:func:`meeting_bands`, or ``bands``), and the nodes where they meet best; None when the coarse fields
    do not meet or an end has no source on the grid (:func:`has_source`).

    Along an optimal path u_start + u_goal = J (on the grid, up to its error), and its point where
    u_start = B_start - m has u_goal <= B_goal - m when B_start + B_goal >= J + 2 m: the two frozen
    sets overlap around the path, with room for the cells the descents read. The meeting node minimises
    u_start + u_goal over the nodes both fronts froze (each value at least ``MEET_SLACK_CELLS`` cells'
    cost below its bound); descending u_goal from it reaches the goal and u_start the start, along the
    same optimal path from its two ends. The nodes are evaluated once, for both fronts.
    """
    h = float(resolution_rad)
    q_lo, shape = check_both_memory(problem, h)
    bands = meeting_bands(problem, h, order, deadline) if bands is None else bands
    if bands is None:
        return None
    b_start, b_goal, c_mid = bands.start, bands.goal, bands.c_mid
    t0 = time.perf_counter()
    nodes = evaluate_nodes(problem, shape, q_lo, h, deadline)
    t_nodes = time.perf_counter() - t0
    start = np.asarray(problem.start, float)
    vgrid = nodes[0].reshape(shape)
    if not (has_source(vgrid, q_lo, h, start) and has_source(vgrid, q_lo, h, np.asarray(problem.goal, float))):
        return None  # a front would have no source (the one-sided march needs none at the start)
    fut = shared_pool().submit(value_function, problem, h, order, deadline, True, b_start, nodes, "compiled", False,
                               start)
    try:
        to_goal = value_function(problem, h, order, deadline, narrow=b_goal, nodes=nodes)
    finally:
        to_start = fut.result()
    ug, us = to_goal.u.reshape(-1), to_start.u.reshape(-1)
    both = np.flatnonzero(np.isfinite(ug) & np.isfinite(us))  # the nodes both fronts froze
    ub, sb = ug[both], us[both]
    slack = MEET_SLACK_CELLS * math.sqrt(problem.n) * h * np.maximum(nodes[1][both], c_mid)
    keep = (ub + slack <= b_goal) & (sb + slack <= b_start)
    idx, total = both[keep], ub[keep] + sb[keep]
    best = np.lexsort((idx, total))[:MEET_CANDIDATES]  # least sum first, ties by node index
    pts = q_lo + np.stack(np.unravel_index(idx[best], shape), axis=1) * h
    return Meeting(to_goal=to_goal, to_start=to_start, values=total[best], nodes=pts.reshape(-1, len(shape)),
                   bands=(b_start, b_goal), nodes_time_s=t_nodes)


def _solve_bidirectional(problem: Problem, o: FastMarchingOptions, deadline: float,
                         stats: dict[str, Any]) -> Plan | None:
    """The plan from :func:`march_both`, or None to march forward (why: stats["bidirectional_fallback"])."""
    h = float(np.deg2rad(o.resolution_deg))
    t0 = time.perf_counter()
    try:  # before anything is evaluated: the two fronts need twice the one-sided march's memory
        check_both_memory(problem, h)
        bands = meeting_bands(problem, h, o.order, deadline)
    except ValueError as exc:
        stats["bidirectional_fallback"] = str(exc)
        return None
    stats["bands_time_s"] = time.perf_counter() - t0
    if bands is None:
        stats["bidirectional_fallback"] = f"the coarse fields ({BOUND_COARSENING} x the spacing) do not meet"
        return None
    stats["bidirectional_share"] = bands.share
    stats["one_sided_share"] = bands.one_sided
    if o.search_direction == "auto" and (bands.share > BIDIRECTIONAL_MAX_SHARE
                                         or bands.one_sided < BIDIRECTIONAL_MIN_ONE_SIDED):
        stats["bidirectional_fallback"] = (
            f"no gain predicted on the coarse grid: the one-sided march would freeze {bands.one_sided:.2f} of it "
            f"(two fronts from {BIDIRECTIONAL_MIN_ONE_SIDED:g} on), the larger front {bands.share:.2f} x its nodes "
            f"(up to {BIDIRECTIONAL_MAX_SHARE:g})")
        return None
    t1 = time.perf_counter()
    try:
        meet = march_both(problem, h, o.order, deadline, bands=bands)
    except ValueError as exc:  # an order-2 march that failed twice
        stats["bidirectional_fallback"] = str(exc)
        return None
    if meet is None:
        stats["bidirectional_fallback"] = "the start's or the goal's front has no source on this grid"
        return None
    fg, fs = meet.to_goal, meet.to_start
    stats.update({**fg.stats, "resolution_deg": float(o.resolution_deg), "order": o.order,
                  "search_direction": "bidirectional", "fmm_time_s": time.perf_counter() - t1 - meet.nodes_time_s,
                  "node_time_s": meet.nodes_time_s, "narrow_band": meet.bands[1],
                  "narrow_band_start": meet.bands[0],
                  "frozen_nodes": fg.stats["frozen_nodes"] + fs.stats["frozen_nodes"],
                  "frozen_nodes_goal": fg.stats["frozen_nodes"], "frozen_nodes_start": fs.stats["frozen_nodes"],
                  "order_used": min(fg.order, fs.order)})
    for f, side in ((fg, "goal"), (fs, "start")):
        if "order_fallback" in f.stats:
            stats[f"order_fallback_{side}"] = f.stats["order_fallback"]
    if meet.values.size == 0:
        stats["bidirectional_fallback"] = "the two fronts did not meet below the band"
        return None
    t1 = time.perf_counter()
    start, goal = (np.asarray(x, float) for x in (problem.start, problem.goal))
    path = None
    for i in range(min(MEET_TRIES, meet.values.size)):  # the next best meeting node if a descent fails
        node = meet.nodes[i]
        to_goal, why = descend(problem, fg, o.step_fraction, deadline, ends=(node, goal))
        to_start, why2 = (descend(problem, fs, o.step_fraction, deadline, ends=(node, start))
                          if to_goal is not None else (None, ""))
        hits = int(fg.stats.get("band_hits", 0)) + int(fs.stats.get("band_hits", 0))
        if to_goal is not None and to_start is not None and not hits:
            path = np.concatenate([to_start[::-1], to_goal[1:]])
            break
        stats["bidirectional_fallback"] = why or why2 or f"the descents read {hits} valid nodes beyond the band"
    if path is None:
        return None
    stats.pop("bidirectional_fallback", None)
    stats.update({"u_start": float(meet.values[i]), "u_meet": float(meet.values[i]), "meeting_tries": i + 1,
                  "descent_time_s": time.perf_counter() - t1, "band_hits": 0, "repair_pushed": 0,
                  "repair_inserted": 0, "descent": "gradient"})
    if not problem.path_valid(path):
        stats["gradient_path_cost"] = problem.path_static_cost_exact(path)
        rep = repair_path(problem, path) if supports_repair(problem) else None
        if rep is None or rep.path is None:
            stats["bidirectional_fallback"] = ("the gradient path cuts a corner of the valid set"
                                               + (f" and its repair failed: {rep.message}" if rep is not None else ""))
            return None
        path = rep.path
        stats["repair_pushed"], stats["repair_inserted"] = rep.pushed, rep.inserted
    return _relaxed_plan(problem, o, path, h, deadline, stats)


def _relaxed_plan(problem: Problem, o: FastMarchingOptions, path: np.ndarray, h: float, deadline: float,
                  stats: dict[str, Any]) -> Plan:
    """The exact plan of a certified path after ``o.relax_rounds`` rounds of :func:`relax_path`."""
    stats["descent_cost"] = problem.path_static_cost_exact(path)
    stats["relax_moves"] = 0
    if o.relax_rounds > 0 and time.perf_counter() < deadline:
        t2 = time.perf_counter()
        # every kept move is two certified segments in place of two (relax_path), so the certified
        # path stays certified without checking it again
        relaxed, moves = relax_path(problem, path, RELAX_STEP * h, o.relax_rounds)
        stats["relax_time_s"] = time.perf_counter() - t2
        if moves:
            path, stats["relax_moves"] = relaxed, moves
    cost = problem.path_static_cost_exact(path)
    stats["descent_points"] = len(path)
    return Plan(status=PlanStatus.EXACT, waypoints=path, cost=cost, stats=stats)


def _frozen_components(fld: ValueField) -> np.ndarray:
    """(shape) bool: valid nodes whose connected component (axis neighbours, fast marching's stencil) has a
    node of finite u. Outside them u is inf with or without a band (the front cannot get there)."""
    from scipy import ndimage

    labels, _ = ndimage.label(fld.valid, structure=ndimage.generate_binary_structure(fld.valid.ndim, 1))
    hit = np.unique(labels[np.isfinite(fld.u)])
    return np.isin(labels, hit[hit > 0])


def _path_bound(problem: Problem, o: FastMarchingOptions, deadline: float, stats: dict[str, Any]) -> float:
    """The exact cost of a cheap valid path (``dijkstra`` at ``BOUND_COARSENING`` x the spacing), or inf.

    Only on grids of at least ``BAND_MIN_NODES`` nodes (below, the bound costs about what the band saves).
    Any valid path costs at least the optimum, and fast marching's u at the start lies within a
    few per cent above it, so ``BAND_FACTOR`` x this bound is a band that usually holds the start;
    when it does not, the planner reruns without it (see :func:`value_function`), so the bound
    decides only the time, never the result.
    """
    from planners.base import get_planner

    h = float(np.deg2rad(o.resolution_deg))
    shape = lattice_shape(np.asarray(problem.q_min, float), np.asarray(problem.q_max, float), h)
    if int(np.prod(shape, dtype=np.int64)) < BAND_MIN_NODES or type(problem).is_valid is not Problem.is_valid:
        return math.inf
    t0 = time.perf_counter()
    left = deadline - t0
    plan = get_planner("dijkstra", resolution_deg=BOUND_COARSENING * o.resolution_deg).plan(
        problem, Budget(max(min(left, 60.0), 1e-3)))
    ok = plan.solved and plan.waypoints is not None and problem.path_valid(plan.waypoints)
    bound = float(problem.path_static_cost_exact(plan.waypoints)) if ok else math.inf
    stats["bound_cost"] = bound
    stats["bound_time_s"] = time.perf_counter() - t0
    return bound


def warmup() -> None:
    """Compile (or load from numba's cache) what the planner runs compiled: the march, the descent, the
    relaxation and, for the band's bound, the lattice search; then plan two tiny two-link problems (one
    free, one with a circle, a box and a floor), so that the node evaluation's and the path checks'
    kernels are compiled too (the runner calls this before timing; without the plans, a worker's
    first fast_marching run on a fresh cache paid 0.4 s of compilation)."""
    from planners.grid import fmm_descent, fmm_kernel, lattice, path_repair
    from planners.problem.definition import warmup_problems

    fmm_kernel.warmup()
    fmm_descent.warmup()
    path_repair.warmup()
    lattice.warmup()
    for problem in warmup_problems():
        FastMarchingPlanner(resolution_deg=15.0).plan(problem, Budget(time_limit_s=120.0))

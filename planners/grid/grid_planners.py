"""The thesis's lattice planners: ``dijkstra``, ``astar`` and ``modified_dijkstra``.

All three search the joint lattice of :mod:`planners.grid.lattice` with the one compiled
kernel of :mod:`planners.grid.search_kernel`, minimising the static objective
sum over edges of 0.5 (c(a) + c(b)) ||q_a - q_b||. The exact start and goal are not
snapped: each is joined to every valid node of the 3^n neighbourhood of its nearest node whose
straight segment ``problem.motion_valid`` certifies (:func:`_connect`), the search starts from
all start connectors and ends at the best goal connector (a virtual source and goal, see
:func:`planners.grid.search_kernel.search`), and the connectors' cost, the same trapezoid
0.5 (c(q) + c(node)) ||q - node|| as every lattice edge, is part of the reported cost. So ``plan.cost`` is
exactly the trapezoid sum over the returned polyline (one piece per segment), and
``problem.path_static_cost(plan.waypoints)`` (the same rule with pieces of at most
``cost_step_rad``) differs from it only by the trapezoid rule's error, at most
sum over segments of (h^2 / 12) max|c''| h, with h the segment length.

``dijkstra`` is exact on its lattice. ``astar`` adds an admissible, consistent
heuristic (exhaustive Dijkstras on the lattice projected along each axis, see
:func:`relaxation_heuristic`), so with weight 1 its cost is Dijkstra's. ``modified_dijkstra``
is liftbench's reading of the thesis's modified Dijkstra (its chapter 4 is not in the
seed): a coarse-to-fine corridor search, see :class:`ModifiedDijkstraPlanner`.
"""

from __future__ import annotations

import itertools
import math
import time
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.base import Budget, Plan, Planner, PlannerOptions, PlanStatus, register_planner
from planners.grid.bidirectional import SEARCH_DIRECTIONS, search_bidirectional, use_bidirectional
from planners.grid.lattice import (
    CONNECTIVITIES,
    NODE_CHUNK,
    Lattice,
    LatticeTimeout,
    abstract_bits,
    build_lattice,
    certify_safe_pairs,
    direction_steps,
    mark_boxes,
)
from planners.grid.search_kernel import SearchResult, StrideGraph, search
from planners.problem import Problem

HEURISTICS = ("projection", "zero")


# ----------------------------------------------------------------------------- options


@dataclass(frozen=True)
class GridOptions(PlannerOptions):
    """Options of every lattice planner.

    Attributes:
        resolution_deg: lattice spacing on every joint, degrees (> 0).
        connectivity: "full" (all 3^n - 1 neighbours, 26 in 3-D, trapezoid edge costs), "axis" (the 2n
            axis neighbours) or "extended" (every primitive step in {-2..2}^n, 98 in 3-D, with the exact
            closed-form edge cost; see :func:`planners.grid.lattice.direction_steps`).
    """

    resolution_deg: float = 5.0
    connectivity: str = "full"

    def __post_init__(self) -> None:
        r = self.resolution_deg
        if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(r) or r <= 0:
            raise ValueError(f"resolution_deg must be a positive number of degrees, got {r!r}")
        if self.connectivity not in CONNECTIVITIES:
            raise ValueError(f"connectivity must be one of {', '.join(CONNECTIVITIES)}, got {self.connectivity!r}")


@dataclass(frozen=True)
class DijkstraOptions(GridOptions):
    """Options of ``dijkstra``.

    Attributes:
        search_direction: "auto" (from both ends on two cores, on lattices of
            :data:`planners.grid.bidirectional.MIN_NODES` nodes and more; forward otherwise),
            "forward" (the thesis's search from the start) or "bidirectional" (forward and backward at
            once, meeting in the middle: the same optimum, see :mod:`planners.grid.bidirectional`).
    """

    search_direction: str = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.search_direction not in SEARCH_DIRECTIONS:
            raise ValueError(f"search_direction must be one of {', '.join(SEARCH_DIRECTIONS)}, "
                             f"got {self.search_direction!r}")


@dataclass(frozen=True)
class AStarOptions(GridOptions):
    """Options of ``astar``.

    Attributes:
        weight: key = g + weight * h; 1 is A* (optimal on the lattice), > 1 weighted A*
            whose cost is at most weight x the optimum.
        heuristic: "projection" (the lower-dimensional relaxation, see
            `relaxation_heuristic` with `projection_blocks`) or "zero" (then A* is Dijkstra).
        reopen: re-open CLOSED nodes reached more cheaply. None (default): the thesis's
            rule at weight 1, off for weight > 1, where re-expansions can multiply the work
            (measured: shelf at 2 deg, weight 2, timed out at 300 s with re-opening) and the
            weight x optimum bound holds without them since the heuristic is consistent.
    """

    weight: float = 1.0
    heuristic: str = "projection"
    reopen: bool | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w < 1:
            raise ValueError(f"weight must be a number >= 1, got {w!r}")
        if self.heuristic not in HEURISTICS:
            raise ValueError(f"heuristic must be one of {', '.join(HEURISTICS)}, got {self.heuristic!r}")


@dataclass(frozen=True)
class ModifiedDijkstraOptions(GridOptions):
    """Options of ``modified_dijkstra``.

    Attributes:
        coarsen: the coarse lattice's spacing is coarsen x resolution_deg (integer >= 2).
        corridor: initial half-width of the corridor around the coarse path, in fine cells (>= 1).
        max_widenings: how many times the corridor may be doubled when the fine path
            touches its wall (>= 0).
        certify: keep doubling the corridor (beyond ``max_widenings``) until the result is
            certified optimal on the lattice (see :func:`corridor_certificate`), so the cost is
            always ``dijkstra``'s. False: stop as before and report ``optimality`` honestly.
    """

    coarsen: int = 4
    corridor: int = 2
    max_widenings: int = 3
    certify: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, lo in (("coarsen", 2), ("corridor", 1), ("max_widenings", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or v != int(v) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))
        if not isinstance(self.certify, bool):
            raise ValueError(f"certify must be true or false, got {self.certify!r}")


# ----------------------------------------------------------------------------- shared pipeline


class _Failure(Exception):
    def __init__(self, status: PlanStatus, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass
class _Ends:
    """The exact start and goal joined to lattice nodes: every valid node of the 3^n neighbourhood of
    the nearest node (or, when none joins, the nearest valid node) by a certified segment.

    Attributes:
        starts, goals: (k,) node indices joined to the start / goal.
        start_costs, goal_costs: (k,) connector costs by the lattice's edge rule
            (``Lattice.segment_cost``: trapezoid, or exact for "extended").
        s0, g0: the nearest of them (for corridors and heuristics that want one node).
    """

    starts: np.ndarray
    start_costs: np.ndarray
    goals: np.ndarray
    goal_costs: np.ndarray

    @property
    def s0(self) -> int:
        return int(self.starts[0])

    @property
    def g0(self) -> int:
        return int(self.goals[0])

    def goal_cost_of(self, node: int) -> float:
        return float(self.goal_costs[np.flatnonzero(self.goals == node)[0]])


def neighbourhood_nodes(lat: Lattice, q: np.ndarray) -> np.ndarray:
    """Lattice nodes of the 3^n block around the node nearest to q (clipped to the lattice), sorted by
    distance to q (ties by index); (k,) int64. It holds the 2^n corners of the cell containing q."""
    m = np.asarray(lat.shape)
    kr = np.clip(np.rint((q - lat.q_lo) / lat.resolution_rad), 0, m - 1).astype(np.int64)
    lo, hi = np.maximum(kr - 1, 0), np.minimum(kr + 1, m - 1)
    grids = np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij")
    idx = np.sort(lat.index(np.stack([gr.ravel() for gr in grids], axis=-1)))
    d = np.linalg.norm(lat.config(idx) - q, axis=1)
    return idx[np.argsort(d, kind="stable")]


def _connect(problem: Problem, lat: Lattice, deadline: float | None) -> _Ends:
    """Join the exact start and goal to lattice nodes by certified straight segments.

    Every valid node of the 3^n neighbourhood whose segment to the end is certified valid
    becomes a connector (the search starts from all of them, each with its connector's cost,
    and ends at whichever goal connector gives the cheapest total), so a blocked nearest node
    does not fail the search when another connects. When none of them joins, the nearest valid
    node anywhere is tried.
    """
    out = []
    for which in ("start", "goal"):
        q = getattr(problem, which)
        cand = neighbourhood_nodes(lat, q)
        lat.evaluate(cand, deadline=deadline)
        cand = cand[lat.valid[cand] == 1]
        if cand.size:
            ok = np.asarray(problem.motion_valid(q, lat.config(cand)), dtype=bool)
            cand = cand[ok]
        if cand.size == 0:
            node = lat.nearest_valid(q, deadline=deadline)
            if node < 0:
                raise _Failure(PlanStatus.FAILED,
                               f"no valid lattice node at {_res_deg(lat):g} deg to join the {which} to")
            qn = lat.config(node)
            if not bool(problem.motion_valid(q, qn)):
                why = problem.motion_invalid_reason(q, qn)
                raise _Failure(
                    PlanStatus.FAILED,
                    f"no straight segment from the {which} to a valid lattice node of its neighbourhood, "
                    f"nor to its nearest valid lattice node {np.round(np.rad2deg(qn), 3).tolist()} deg, is a "
                    f"certified valid motion" + (f" ({why})" if why else ""),
                )
            cand = np.array([node], dtype=np.int64)
        out.append((cand, np.asarray(lat.segment_cost(q, lat.config(cand)), dtype=float).reshape(-1)))
    return _Ends(out[0][0], out[0][1], out[1][0], out[1][1])


def _res_deg(lat: Lattice) -> float:
    return float(np.rad2deg(lat.resolution_rad))


def _waypoints(problem: Problem, lat: Lattice, path: np.ndarray) -> np.ndarray:
    pts = [problem.start[None, :], lat.config(path), problem.goal[None, :]]
    w = np.concatenate(pts, axis=0)
    keep = np.ones(len(w), dtype=bool)
    if np.linalg.norm(w[1] - w[0]) < 1e-12:
        keep[1] = False
    if len(w) > 2 and np.linalg.norm(w[-1] - w[-2]) < 1e-12:
        keep[-2] = False
    return w[keep]


def _lattice_stats(lat: Lattice) -> dict[str, Any]:
    st = lat.stats
    return {
        "lattice_nodes": lat.n_nodes,
        "lattice_shape": list(lat.shape),
        "resolution_deg": _res_deg(lat),
        "connectivity": lat.connectivity,
        "nodes_evaluated": int(st.get("nodes_evaluated", 0)),
        "valid_fraction": lat.valid_fraction(),
        "edges_certified": int(st.get("edges_certified", 0)),
        "edges_dense_checked": int(st.get("edges_dense_checked", 0)),
        "edge_check": lat.edge_check,
        "lattice_bytes": lat.nbytes(),
    }


def _search_stats(res: SearchResult) -> dict[str, Any]:
    return {"expanded": res.expanded, "generated": res.generated, "reopened": res.reopened,
            "search_bytes": res.search_bytes}


def _status_of(res: SearchResult, what: str) -> tuple[PlanStatus, str]:
    if res.found:
        return PlanStatus.EXACT, ""
    if res.status == "timeout":
        return PlanStatus.TIMEOUT, f"time limit reached during the {what} after {res.expanded} expansions"
    if res.status == "limit":
        return PlanStatus.TIMEOUT, f"expansion limit reached during the {what} ({res.expanded} expansions)"
    return PlanStatus.FAILED, (f"the goal is not reachable on the lattice: OPEN emptied after "
                               f"{res.expanded} expansions")


def _plan_from_search(problem: Problem, lat: Lattice, ends: _Ends, res: SearchResult,
                      stats: dict[str, Any], what: str = "search") -> Plan:
    status, msg = _status_of(res, what)
    if status is not PlanStatus.EXACT:
        return Plan(status=status, message=msg, stats=stats)
    return Plan(status=PlanStatus.EXACT, waypoints=_waypoints(problem, lat, res.path),
                cost=res.cost + ends.goal_cost_of(res.goal_node), stats=stats)


class _LatticePlanner(Planner):
    exact_on_discretisation = True
    needs_lattice = True
    supports_max_iterations = True  # Budget.max_iterations caps the search's expansions -> timeout

    def _build(self, problem: Problem, resolution_deg: float, deadline: float) -> Lattice:
        return build_lattice(problem, float(np.deg2rad(resolution_deg)), self.options.connectivity,
                             deadline=deadline)

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        t0 = time.perf_counter()
        deadline = budget.deadline(t0)
        try:
            return self._solve(problem, budget, deadline)
        except LatticeTimeout:
            return Plan(status=PlanStatus.TIMEOUT, stats={"build_time_s": time.perf_counter() - t0},
                        message=f"time limit ({budget.time_limit_s:g} s) reached while building the lattice")
        except _Failure as f:
            return Plan(status=f.status, message=f.message)

    @abstractmethod
    def _solve(self, problem: Problem, budget: Budget, deadline: float) -> Plan:
        """The planner's search, given a built problem and the absolute deadline."""


def _run_search(lat: Lattice, ends: _Ends, budget: Budget, deadline: float, **kw: Any) -> SearchResult:
    return search(lat.graph(), ends.starts, ends.goals, start_cost=ends.start_costs, goal_cost=ends.goal_costs,
                  deadline=deadline, max_expansions=budget.max_iterations, **kw)


# ----------------------------------------------------------------------------- dijkstra


@register_planner
class DijkstraPlanner(_LatticePlanner):
    """Dijkstra's search on the joint lattice (the thesis, sec. 2.2): OPEN / CLOSE lists, re-opening.

    Exact on its lattice: the returned cost is the smallest trapezoid cost of any lattice
    path between the start's and the goal's nearest valid nodes, plus the two connectors.
    By default (``search_direction="auto"``) the search runs from both ends at once on two cores
    (:mod:`planners.grid.bidirectional`): the same optimum and, where it is unique, the same path;
    ``stats["search_direction"]`` says which ran.
    """

    name = "dijkstra"
    Options = DijkstraOptions

    def _solve(self, problem: Problem, budget: Budget, deadline: float) -> Plan:
        o = self.options
        lat = self._build(problem, o.resolution_deg, deadline)
        ends = _connect(problem, lat, deadline)
        graph = lat.graph()
        if use_bidirectional(graph, o.search_direction):
            res = search_bidirectional(graph, ends.starts, ends.goals, start_cost=ends.start_costs,
                                       goal_cost=ends.goal_costs, deadline=deadline,
                                       max_expansions=budget.max_iterations)
        else:
            res = _run_search(lat, ends, budget, deadline)
        stats = {**_search_stats(res), **_lattice_stats(lat), "search_direction":
                 "bidirectional" if "expanded_backward" in res.extra else "forward",
                 "build_time_s": lat.stats["build_time_s"], "search_time_s": res.search_time_s}
        for half in ("forward", "backward"):  # the fraction of each half's per-node state it initialised
            if f"committed_{half}" in res.extra:
                stats[f"state_committed_{half}"] = res.extra[f"committed_{half}"]
        return _plan_from_search(problem, lat, ends, res, stats)


# ----------------------------------------------------------------------------- astar


def block_abstraction(lat: Lattice, block: tuple[int, ...]) -> tuple[StrideGraph, tuple[int, ...]]:
    """The lattice abstracted into blocks of ``block`` nodes per axis: a relaxation that never overestimates.

    Fine node k maps to the abstract node k // block. The abstract node rate is the
    minimum of c over the valid fine nodes of its block (abstract nodes with none have
    no edges); the abstract lattice has the edge A -> B, step S = B - A in {-1, 0, 1}^n,
    whenever a valid fine edge joins a node of A to a node of B, and its cost is the
    usual trapezoid 0.5 (r(A) + r(B)) delta ||S||. Blocks of the whole axis length drop
    that axis (a projection).

    Every fine edge v -> u (step s) either stays inside one block or crosses to a block
    at step S with S_a != 0 only where s_a != 0, so ||S|| <= ||s||; with r <= c at both
    ends the abstract edge costs at most the fine one. See :func:`relaxation_heuristic`.
    """
    shape = np.asarray(lat.shape, dtype=np.int64)
    blk = np.minimum(np.asarray(block, dtype=np.int64), shape)
    if np.any(blk < 1):
        raise ValueError(f"block sizes must be >= 1, got {block}")
    ashape = tuple(int(x) for x in -(-shape // blk))
    exact = lat.edge_cost == "exact"
    if exact:
        return _projection_of_exact(lat, blk, ashape)
    # abstract node rate: min over each block (padded with inf)
    rv = np.where(lat.valid == 1, lat.rate, np.inf).reshape(lat.shape)
    pad = [(0, int(a * b - m)) for a, b, m in zip(ashape, blk, shape, strict=True)]
    rv = np.pad(rv, pad, constant_values=np.inf)
    split = []
    for a, b in zip(ashape, blk, strict=True):
        split += [a, int(b)]
    arate = rv.reshape(split).min(axis=tuple(range(1, 2 * lat.n, 2))).reshape(-1)
    asteps = direction_steps(lat.n, lat.connectivity)
    tmap = np.full(3 ** lat.n, -1, dtype=np.int64)
    codes = (asteps + 1) @ (3 ** np.arange(lat.n - 1, -1, -1))
    tmap[codes] = np.arange(len(asteps))
    abits = np.zeros((arate.size, (len(asteps) + 7) // 8), np.uint8)
    dropped = blk == shape
    if np.all(dropped | (blk == 1)):
        # a projection: the abstract step of a fine step is the step with the dropped axes
        # zeroed, wherever the edge is, so OR the bits along the dropped axes and map them
        axes = tuple(int(a) for a in np.flatnonzero(dropped & (shape > 1)))
        fb = lat.edge_bits.reshape(*lat.shape, -1)
        if axes:
            fb = np.bitwise_or.reduce(fb, axis=axes, keepdims=True)
        fb = fb.reshape(arate.size, -1)
        ps = np.where(dropped, 0, lat.steps)
        pcode = (ps + 1) @ (3 ** np.arange(lat.n - 1, -1, -1))
        for d in range(len(lat.steps)):
            e = tmap[pcode[d]]
            if e < 0 or not np.any(ps[d]):
                continue
            on = (fb[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1)
            abits[:, e >> 3] |= on << np.uint8(e & 7)
    else:
        abstract_bits(lat.edge_bits, lat.valid, shape, lat.steps, blk, np.asarray(ashape, dtype=np.int64),
                      tmap, abits)
    astrides = np.array([int(np.prod(ashape[i + 1:])) for i in range(lat.n)], dtype=np.int64)
    # abstract nodes near the upper border may have neighbours outside: never set (no fine edge leads there)
    graph = StrideGraph(np.where(np.isfinite(arate), arate, 0.0), abits, asteps @ astrides,
                        np.linalg.norm(asteps, axis=1) * lat.resolution_rad)
    return graph, ashape


def lower_rates(lat: Lattice) -> np.ndarray:
    """l(v) <= c(q) for every q with |q_a - q_v,a| <= delta on every axis; (N,), inf at invalid nodes.

    Such a box holds the first half of every edge of the extended stencil (|step_a| <= 2) out of
    v, so an edge's exact cost is at least 0.5 (l(v) + l(u)) times its length. In the box,
    |phi_j - phi_j(v)| <= (j + 1) delta, so |tau_i(q) - tau_i(v)| <= R_i = delta sum_{j >= i} |k_j| (j + 1)
    (tau_i = sum_{j >= i} k_j cos phi_j) and c(q) >= sum_i w_i^2 max(0, |tau_i(v)| - R_i)^2 + length weight;
    scaled by 1 - 1e-9 so that rounding cannot make it exceed the closed form.
    """
    p = lat.problem
    k = np.abs(np.asarray(p.arm.gravity_coefficients(), float))
    n = lat.n
    R = np.array([lat.resolution_rad * sum(k[j] * (j + 1) for j in range(i, n)) for i in range(n)]) * (1 + 1e-9)
    out = np.full(lat.n_nodes, np.inf)
    w2 = np.asarray(p.torque_weight, float) ** 2
    for a in range(0, lat.n_nodes, NODE_CHUNK):
        idx = np.arange(a, min(a + NODE_CHUNK, lat.n_nodes))
        ok = lat.valid[idx] == 1
        if not ok.any():
            continue
        tau = p.arm.static_torques(lat.config(idx[ok]))
        m = np.maximum(np.abs(tau) - R, 0.0)
        out[idx[ok]] = (np.sum(w2 * m * m, axis=-1) + p.length_weight) * (1 - 1e-9)
    return out


def _projection_of_exact(lat: Lattice, blk: np.ndarray, ashape: tuple[int, ...]) -> tuple[StrideGraph, tuple]:
    """:func:`block_abstraction` of a lattice with exact edge costs (projections only).

    Abstract rates are the minimum of :func:`lower_rates` over each block, the abstract steps
    every non-zero step in {-2..2}^n (a projected primitive step such as (2, 2, 1) -> (2, 2, 0)
    need not be primitive), costed by the trapezoid: at most every fine edge's exact cost.
    """
    shape = np.asarray(lat.shape, dtype=np.int64)
    dropped = blk == shape
    if not np.all(dropped | (blk == 1)):
        raise ValueError("a lattice with exact edge costs supports projection blocks only")
    n = lat.n
    lr = lower_rates(lat).reshape(lat.shape)
    axes = tuple(int(a) for a in np.flatnonzero(dropped & (shape > 1)))
    arate = (lr.min(axis=axes, keepdims=True) if axes else lr).reshape(-1)
    asteps = np.array(list(np.ndindex(*(5,) * n)), dtype=np.int64).reshape(-1, n) - 2
    asteps = asteps[np.any(asteps != 0, axis=1)]
    tmap = np.full(5 ** n, -1, dtype=np.int64)
    pw = 5 ** np.arange(n - 1, -1, -1)
    tmap[(asteps + 2) @ pw] = np.arange(len(asteps))
    abits = np.zeros((arate.size, (len(asteps) + 7) // 8), np.uint8)
    fb = lat.edge_bits.reshape(*lat.shape, -1)
    if axes:
        fb = np.bitwise_or.reduce(fb, axis=axes, keepdims=True)
    fb = fb.reshape(arate.size, -1)
    ps = np.where(dropped, 0, lat.steps)
    pcode = (ps + 2) @ pw
    for d in range(len(lat.steps)):
        if not np.any(ps[d]):
            continue
        e = tmap[pcode[d]]
        on = (fb[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1)
        abits[:, e >> 3] |= on << np.uint8(e & 7)
    astrides = np.array([int(np.prod(ashape[i + 1:])) for i in range(n)], dtype=np.int64)
    graph = StrideGraph(np.where(np.isfinite(arate), arate, 0.0), abits, asteps @ astrides,
                        np.linalg.norm(asteps, axis=1) * lat.resolution_rad)
    return graph, ashape


def relaxation_heuristic(lat: Lattice, goal: int | np.ndarray, blocks: list[tuple[int, ...]],
                         deadline: float | None = None, goal_cost: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """An admissible and consistent A* heuristic: max over block abstractions of their exact cost-to-go.

    For each block shape, :func:`block_abstraction` gives a relaxed lattice; one
    exhaustive Dijkstra from the goal's block by the same kernel gives d(A), and
    h(v) = max over the abstractions of d(block of v). With several goal nodes (``goal`` an
    array, ``goal_cost`` their connectors' costs to the virtual goal) the Dijkstra starts from
    all their blocks at once, each with its connector's cost, so h bounds the cost to the
    virtual goal (the same argument, with the virtual goal's h = 0).

    Proof of admissibility. Take a fine edge v -> u. Either both ends fall in one block,
    or the abstraction has an edge between their blocks costing at most cost(v, u)
    (see :func:`block_abstraction`). Either way d(A_v) <= cost(v, u) + d(A_u) by the
    triangle inequality in the abstract graph: each d o A is consistent, and so is the
    maximum; with h(goal) = 0, summing along any fine path to the goal (telescoping)
    gives h(v) <= its cost, so h never overestimates. The inequality holds edge by edge
    in floating point as well (a minimum, a sum and products by lengths that are
    computed alike are all monotone), so A* with weight 1 returns Dijkstra's cost. A
    node whose block cannot reach the goal's gets h = inf and is never opened: no fine
    path from it exists either.

    Returns:
        h: (N,) float64; info: seconds and expansions spent.
    """
    t0 = time.perf_counter()
    goals = np.atleast_1d(np.asarray(goal, dtype=np.int64))
    gcost = np.zeros(goals.size) if goal_cost is None else np.broadcast_to(np.asarray(goal_cost, float), goals.shape)
    goal_c = lat.coords(goals)
    h = None
    expanded = 0
    for block in blocks:
        graph, ashape = block_abstraction(lat, block)
        blk = np.minimum(np.asarray(block, dtype=np.int64), np.asarray(lat.shape))
        agoal = np.ravel_multi_index(tuple((goal_c // blk).T), ashape).astype(np.int64)
        if goals.size == 1 and goal_cost is None:
            res = search(graph, int(agoal[0]), -1, deadline=deadline)
        else:
            res = search(graph, agoal, -1, start_cost=gcost, deadline=deadline)
        if res.status == "timeout":
            raise LatticeTimeout
        expanded += res.expanded
        d = res.g.reshape(ashape)
        for a, b in enumerate(blk):  # back to the fine lattice: repeat each block, crop the padding
            d = np.repeat(d, int(b), axis=a)
        d = d[tuple(slice(0, m) for m in lat.shape)]
        h = np.ascontiguousarray(d) if h is None else np.maximum(h, d, out=h)
    if h is None:
        h = np.zeros(lat.shape)
    return h.reshape(-1), {"heuristic_time_s": time.perf_counter() - t0, "heuristic_expanded": expanded}


def projection_blocks(shape: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The default relaxations: for each axis, the lattice projected along it (block = that whole axis)."""
    out = []
    for a in range(len(shape)):
        b = [1] * len(shape)
        b[a] = int(shape[a])
        out.append(tuple(b))
    return out


@register_planner
class AStarPlanner(_LatticePlanner):
    """A* on the joint lattice with an admissible, consistent projection heuristic; weight > 1: weighted A*.

    With weight = 1 its cost equals ``dijkstra``'s on the same lattice; with weight w > 1
    it is at most w times that. The heuristic (see `relaxation_heuristic` with `projection_blocks`) is the
    max over axes of an exact Dijkstra on the lattice projected along that axis. The
    obvious min(rate) x distance is zero on this arm (hanging straight down has no
    gravity torque), so it would prune nothing.
    """

    name = "astar"
    Options = AStarOptions

    def _solve(self, problem: Problem, budget: Budget, deadline: float) -> Plan:
        o = self.options
        lat = self._build(problem, o.resolution_deg, deadline)
        ends = _connect(problem, lat, deadline)
        info: dict[str, Any] = {"heuristic": o.heuristic, "weight": float(o.weight)}
        h = None
        if o.heuristic == "projection":
            h, hinfo = relaxation_heuristic(lat, ends.goals, projection_blocks(lat.shape), deadline,
                                            goal_cost=ends.goal_costs)
            info.update(hinfo)
            info["h_start"] = float(h[ends.s0])
        reopen = o.weight == 1 if o.reopen is None else bool(o.reopen)
        info["reopen"] = reopen
        res = _run_search(lat, ends, budget, deadline, heuristic=h, weight=float(o.weight), reopen=reopen)
        stats = {**_search_stats(res), **_lattice_stats(lat), **info,
                 "build_time_s": lat.stats["build_time_s"],
                 "search_time_s": res.search_time_s + info.get("heuristic_time_s", 0.0)}
        return _plan_from_search(problem, lat, ends, res, stats)


# ----------------------------------------------------------------------------- modified dijkstra


def relaxed_lattice(fine: Lattice, deadline: float | None = None) -> Lattice:
    """A relaxation of ``fine`` evaluated everywhere without motion checks: edges between all valid neighbours.

    Nodes: ``fine``'s where evaluated, else valid by ``problem.is_valid`` (torques, bounds,
    obstacles; the stock problem's batched path); edges: every pair of valid neighbours, no
    motion check. Every valid edge of ``fine`` is an edge here, with the same cost, so shortest
    paths here are lower bounds of those of ``fine``.
    """
    p = fine.problem
    rl = build_lattice(p, fine.resolution_rad, fine.connectivity, evaluate=False)
    own = type(p).is_valid is Problem.is_valid and type(p).static_cost_rate is Problem.static_cost_rate
    todo = np.flatnonzero(fine.evaluated == 0)
    done = fine.evaluated == 1
    rl.valid[done] = fine.valid[done]
    rl.rate[done] = fine.rate[done]
    for a in range(0, todo.size, NODE_CHUNK):
        if deadline is not None and time.perf_counter() > deadline:
            raise LatticeTimeout
        idx = todo[a:a + NODE_CHUNK]
        q = rl.config(idx)
        if own:
            tau = p.arm.static_torques(q)
            clear = p.link_clearances(q, depth=False) if p.obstacles else None
            ok = np.asarray(p.valid_from(q, tau, clear), dtype=bool)
            rate = p.cost_rate_from(tau)
        else:
            ok = np.asarray(p.is_valid(q), dtype=bool)
            rate = p.static_cost_rate(q)
        rl.valid[idx] = ok
        rl.rate[idx] = np.where(ok, rate, 0.0)
    rl.evaluated[:] = 1
    D = len(rl.steps)
    certify_safe_pairs(rl, rl.valid.astype(bool), (np.arange(D) >= D // 2).astype(np.uint8))
    return rl


@dataclass
class CorridorBound:
    """Lower bounds, from both ends, of any lattice path through a node (see :func:`corridor_certificate`).

    Attributes:
        through: (N,) h_start(v) + h_goal(v): shortest costs on the relaxed lattice from the start
            node and from the goal node.
        seconds: time to build it.
    """

    through: np.ndarray
    seconds: float


def corridor_bound(fine: Lattice, ends: _Ends, deadline: float | None = None) -> CorridorBound:
    """Exhaustive Dijkstras on :func:`relaxed_lattice` from the start's and the goal's connectors, summed.

    Each search starts from every connector node of its end with the connector's cost, so
    ``through[v]`` bounds from below the cost, connectors included, of any path from the exact
    start to the exact goal through v. The projection heuristics of both ends (the cheaper
    bound) certified none of 19 random cluttered two-link problems at 4 deg: a projection of a
    2-D lattice onto a line forgets almost everything. The exact relaxed costs are far tighter,
    for two searches without motion checks.
    """
    t0 = time.perf_counter()
    rl = relaxed_lattice(fine, deadline)
    g = rl.graph()
    hs = search(g, ends.starts, -1, start_cost=ends.start_costs, deadline=deadline)
    hg = search(g, ends.goals, -1, start_cost=ends.goal_costs, deadline=deadline)
    if "timeout" in (hs.status, hg.status):
        raise LatticeTimeout
    through = hs.g + hg.g
    through[rl.valid == 0] = np.inf
    return CorridorBound(through=through, seconds=time.perf_counter() - t0)


def corridor_certificate(bound: CorridorBound, allowed: np.ndarray | None, found: float) -> tuple[bool, float]:
    """Is the corridor's shortest path (cost ``found``, both connectors included) optimal on the lattice?

    A lattice path that is not inside the corridor visits a node v outside it; its cost, connectors
    included, is at least h_start(v) + h_goal(v) (shortest costs on the relaxed lattice from the
    connectors, whose paths cost at most those of the real one; edge costs are symmetric).
    So if the minimum over v outside of that sum is >= found, no path leaving the corridor is
    cheaper. Returns (certified, that lower bound; inf when nothing lies outside).
    """
    if allowed is None:
        return True, math.inf
    out = bound.through[np.asarray(allowed) == 0]
    lb = float(out.min()) if out.size else math.inf
    return bool(lb >= found), lb


def _raster(points: np.ndarray) -> np.ndarray:
    """Lattice cells on the polyline through integer points ((k, n)), as unique (m, n) coordinates."""
    cells = [points[:1]]
    for a, b in itertools.pairwise(points):
        m = int(np.max(np.abs(b - a)))
        if m == 0:
            continue
        t = np.arange(1, 2 * m + 1) / (2 * m)  # half-cell steps: every crossed cell is hit
        cells.append(np.rint(a + t[:, None] * (b - a)).astype(np.int64))
    return np.unique(np.concatenate(cells, axis=0), axis=0)


@register_planner
class ModifiedDijkstraPlanner(_LatticePlanner):
    """Coarse-to-fine corridor Dijkstra: liftbench's reading of the thesis's modified Dijkstra (ch. 4).

    The thesis's chapter 4 is not available, only its aim (sec. 2.2): keep Dijkstra's
    optimality while searching about as little as A*. liftbench reads it as a
    coarse-to-fine corridor search:

    1. an exact Dijkstra on a lattice ``coarsen`` times coarser (its nodes are fine nodes);
    2. a fine Dijkstra restricted to the nodes within ``corridor`` fine cells (Chebyshev
       distance) of the coarse path, polyline from the fine start node through the coarse
       nodes to the fine goal node; only those nodes are evaluated (validity, cost, edges);
    3. if the fine path touches the corridor's wall (a node at the full half-width) or
       the corridor holds no path, the half-width is doubled and step 2 repeated, at most
       ``max_widenings`` times. If the corridor still holds no path, or the coarse search
       found none, the whole fine lattice is searched, so the planner finds a path
       whenever ``dijkstra`` does.

    The corridor is a subgraph of the fine lattice, so the cost is never below
    ``dijkstra``'s; it equals it when the last stage covered the whole lattice. Otherwise
    ``stats["optimality"]`` says whether it is certified optimal on the lattice
    ("certified") or not ("unverified"), by :func:`corridor_certificate` (a lower bound on
    every path leaving the corridor, from shortest costs on a relaxed lattice from both ends).
    With ``certify = true`` the corridor keeps doubling until certified, so the cost is
    ``dijkstra``'s. Expansions are summed over all stages.
    """

    name = "modified_dijkstra"
    Options = ModifiedDijkstraOptions

    def _solve(self, problem: Problem, budget: Budget, deadline: float) -> Plan:
        o = self.options
        t0 = time.perf_counter()
        stages: list[dict[str, Any]] = []
        totals = {"expanded": 0, "generated": 0, "reopened": 0}
        search_time = 0.0

        def add(kind: str, res: SearchResult, e: _Ends, **extra: Any) -> None:
            # the stage's cost includes both connectors, like plan.cost
            nonlocal search_time
            for k in totals:
                totals[k] += getattr(res, k)
            search_time += res.search_time_s
            stages.append({"stage": kind, "status": res.status, "expanded": res.expanded,
                           "cost": res.cost + e.goal_cost_of(res.goal_node) if res.found else float("inf"),
                           **extra})

        # 1. coarse lattice, exact
        coarse_path = None
        coarse = self._build(problem, o.resolution_deg * o.coarsen, deadline)
        build_time = coarse.stats["build_time_s"]
        try:
            cends = _connect(problem, coarse, deadline)
        except _Failure as f:
            cends = None
            stages.append({"stage": "coarse", "status": "failed", "expanded": 0, "message": f.message})
        if cends is not None:
            cres = _run_search(coarse, cends, budget, deadline)
            add("coarse", cres, cends, nodes=coarse.n_nodes)
            if cres.status in ("timeout", "limit"):
                return Plan(status=_status_of(cres, "coarse search")[0],
                            message=_status_of(cres, "coarse search")[1],
                            stats={**totals, "stages": stages})
            if cres.found:
                coarse_path = coarse.coords(cres.path) * o.coarsen
        # 2. fine lattice, evaluated lazily
        fine = build_lattice(problem, float(np.deg2rad(o.resolution_deg)), o.connectivity, evaluate=False)
        ends = _connect(problem, fine, deadline)
        shape = np.asarray(fine.shape, dtype=np.int64)
        N = fine.n_nodes
        whole = int(shape.max())
        w = o.corridor
        widenings = 0
        res = None
        touched = False
        if coarse_path is not None:
            pts = np.concatenate([fine.coords(ends.s0)[None], coarse_path, fine.coords(ends.g0)[None]])
            cells = _raster(pts)
            while True:
                allowed = np.zeros(N, np.uint8)
                if w >= whole:
                    allowed[:] = 1
                else:
                    mark_boxes(shape, cells, w, allowed)
                region = np.flatnonzero(allowed)
                fine.evaluate(region, deadline=deadline)
                res = _run_search(fine, ends, budget, deadline, allowed=None if w >= whole else allowed)
                if res.status in ("timeout", "limit"):
                    add("corridor", res, ends, width=w, nodes=int(region.size))
                    break
                touched = False
                if res.found and w < whole:
                    pc = fine.coords(res.path)
                    dist = np.abs(pc[:, None, :] - cells[None, :, :]).max(axis=2).min(axis=1)
                    touched = bool(np.any(dist >= w))
                add("corridor", res, ends, width=w, nodes=int(region.size), touched_wall=touched)
                if w >= whole or (res.found and not touched):
                    break
                if widenings >= o.max_widenings:
                    break
                w = min(2 * w, whole)
                widenings += 1
        optimality = "unverified"
        bound_lb = math.nan
        cert_time = 0.0
        if res is not None and res.found:
            if w >= whole:
                optimality = "certified"
            else:
                bound = corridor_bound(fine, ends, deadline)
                cert_time = bound.seconds
                ok_cert, bound_lb = corridor_certificate(bound, allowed, res.cost + ends.goal_cost_of(res.goal_node))
                while not ok_cert and o.certify and w < whole:
                    w = min(2 * w, whole)
                    widenings += 1
                    allowed = np.zeros(N, np.uint8)
                    if w >= whole:
                        allowed[:] = 1
                    else:
                        mark_boxes(shape, cells, w, allowed)
                    region = np.flatnonzero(allowed)
                    fine.evaluate(region, deadline=deadline)
                    res = _run_search(fine, ends, budget, deadline, allowed=None if w >= whole else allowed)
                    add("certify", res, ends, width=w, nodes=int(region.size))
                    if not res.found:
                        break
                    ok_cert, bound_lb = corridor_certificate(bound, None if w >= whole else allowed,
                                                             res.cost + ends.goal_cost_of(res.goal_node))
                optimality = "certified" if ok_cert and res.found else "unverified"
        if res is None or not (res.found or res.status in ("timeout", "limit")):
            # no coarse path, or no path inside the widest corridor: the whole fine lattice
            fine.evaluate(None, deadline=deadline)
            w = whole
            res = _run_search(fine, ends, budget, deadline)
            add("whole", res, ends, width=w, nodes=N)
            touched = False
            optimality = "certified" if res.found else "unverified"
        fine.release_build_arrays()
        build_time += fine.stats.get("build_time_s", 0.0)
        stats = {**totals, "search_bytes": res.search_bytes, **_lattice_stats(fine),
                 "stages": len(stages), "stage_log": stages, "corridor_width": int(w),
                 "widenings": widenings, "whole_lattice": bool(w >= whole), "touched_wall": touched,
                 "optimality": optimality, "certificate_lower_bound": bound_lb,
                 "certificate_time_s": cert_time, "certify": o.certify,
                 "coarse_resolution_deg": float(o.resolution_deg * o.coarsen),
                 "build_time_s": build_time, "search_time_s": search_time,
                 "total_time_s": time.perf_counter() - t0}
        return _plan_from_search(problem, fine, ends, res, stats, what="corridor search")


# ----------------------------------------------------------------------------- warm-up


def warmup() -> float:
    """Compile (or load from numba's cache) everything the lattice planners run; returns seconds.

    The lattice's kernels alone (:func:`planners.grid.lattice.warmup`) leave the exact-edge model,
    the connectors' certified segments, the relaxed lattice of the corridor certificate and the
    obstacle kernels to the first real plan, so each planner variant plans two tiny two-link
    problems here (one free, one with a circle, a box and a floor): a runner's worker calls this
    once, and no JIT compilation is charged to a run's planning time.
    """
    from planners.base import get_planner
    from planners.grid.bidirectional import warmup as bidirectional_warmup
    from planners.grid.lattice import warmup as lattice_warmup
    from planners.problem.definition import warmup_problems

    t0 = time.perf_counter()
    lattice_warmup()
    bidirectional_warmup()
    variants = (("dijkstra", {}), ("dijkstra", {"connectivity": "extended"}),
                ("dijkstra", {"search_direction": "bidirectional"}),
                ("dijkstra", {"connectivity": "extended", "search_direction": "bidirectional"}), ("astar", {}),
                ("astar", {"connectivity": "extended"}), ("modified_dijkstra", {"certify": True}),
                ("modified_dijkstra", {"connectivity": "extended", "certify": True}))
    for problem in warmup_problems():
        for name, opts in variants:
            get_planner(name, resolution_deg=15.0, **opts).plan(problem, Budget(time_limit_s=120.0))
    return time.perf_counter() - t0

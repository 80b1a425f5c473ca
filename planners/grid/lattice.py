"""The joint lattice: nodes q_lo + k * delta on every axis, edges to the 3^n - 1 (or 2n, or wider) neighbours.

Node validity and node cost rate come from the problem's own batched functions
(``problem.is_valid``, ``problem.static_cost_rate``), evaluated for all nodes in a few
chunked calls. An edge a -> b exists when both nodes are valid and the straight
motion between them is certified valid, ``problem.motion_valid(a, b)`` (the certified check
of :mod:`planners.problem.motion`); its cost is the
trapezoid 0.5 (c(a) + c(b)) ||q_a - q_b|| ("full", "axis"), or the exact closed-form integral
of c along the edge ("extended", :mod:`planners.grid.exact_edges`). Edge validity is kept as one bit per
(node, direction) in ``edge_bits``, the form the search kernel reads.

Fast edge validity (``edge_check="lipschitz"``, the default for a plain :class:`Problem`):
calling the certified check on all ~26 N edges costs more than needed for millions of
nodes, so every edge is first tested, from the node margins already computed, against
the bound that the certified check applies first to a whole segment (below), and only
the edges it cannot certify go to the certified check (batched), which subdivides; for the
stock problem from their end nodes' exact margins, computed once per node
(:func:`planners.problem.motion.motion_rows_ends`, the same verdicts as ``problem.motion_valid``,
tested): on shelf at 2 deg the ends were 2 of the 5 configurations an edge's check evaluated.
Along a segment q(s) = q_a + s (q_b - q_a), s in [0, 1],
the absolute link angles phi_j(s) move linearly by dphi_j = sum_{l <= j} dq_l.

* Torques. tau_i(q) = sum_{j >= i} k_j cos phi_j, so |d tau_i / ds| <= B_i = sum_{j >= i} |k_j| |dphi_j|
  and the margin m_i(s) = tau_max_i - |tau_i(s)| satisfies m_i(s) >= m_i(a) - s B_i and
  m_i(s) >= m_i(b) - (1 - s) B_i. The larger of the two lines is smallest where they cross,
  at (m_i(a) + m_i(b) - B_i) / 2. So m_i(a) + m_i(b) > B_i proves |tau_i| < tau_max_i on the
  whole segment; so does min(m_i(a), m_i(b)) > C_i = sum_{j >= i} |k_j| dphi_j^2 / 8, the second-order
  test (the margin lies at most C_i below its chord; see :mod:`planners.problem.motion`). A joint
  passes when either does.
* Collisions. Every point of link l lies at p_l + t L_l u(phi_l) and moves by at most
  D_l = sum_{l' <= l} L_l' |dphi_l'| over the segment (|d u / d phi| = 1), hence by at
  most s D_l from q_a and (1 - s) D_l from q_b. The distance from a set of points to an
  obstacle is 1-Lipschitz in every point, so with the per-link clearances c_l (distance
  minus link radius, exact for circles, boxes and floors), c_l(a) + c_l(b) > D_l proves
  the link clear on the whole segment.
* Bounds. The joint box is convex, so a segment between two lattice nodes stays inside.

An edge so certified is valid on the continuous segment, and ``motion_valid`` certifies it
too (same bound, exact margins), so the edge set equals the ``edge_check="dense"`` one
(every edge through ``motion_valid``; a test compares them, and checks both against an
independent geometric oracle). Margins and clearances are stored as uint16 whole numbers of a quantum
(1/4096 of the largest bound they are tested against), rounded down and shrunk by a relative 1e-12,
and the bounds are inflated by a relative 1e-9, so storage and rounding cannot make the test unsound
(they can only send an edge within a quantum of its bound to the dense check).
Problems whose validity functions are overridden (test doubles) or obstacles of other
kinds fall back to ``edge_check="dense"``.

A full build evaluates its nodes in chunks on one thread per core (:func:`build_threads`):
each chunk writes only its own nodes' entries with the same operations as the serial build,
so the result is the same bit for bit (tested). Nodes can also be evaluated lazily, for a
region only (:meth:`Lattice.evaluate`), which is how ``modified_dijkstra`` builds its
corridor without touching the rest of the lattice.
"""

from __future__ import annotations

import time
from concurrent.futures import wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from planners.grid import search_kernel
from planners.grid.exact_edges import exact_edge_model
from planners.grid.search_kernel import StrideGraph
from planners.grid.threads import cores, shared_pool
from planners.problem import Problem
from planners.problem.motion import VALID, margin_rows, motion_rows_ends, valid_row
from planners.problem.obstacles import Box, Circle, Floor
from planners.problem.static_cost import cost_rate_row

CONNECTIVITIES = ("full", "axis", "extended")
MAX_LATTICE_NODES = 400_000_000
# the largest grid any planner allocates, bytes; a grid needing more is refused before allocating
MEMORY_LIMIT_BYTES = 8 * 2**30
NODE_CHUNK = 1 << 15  # nodes per batched call of the problem's functions
PAIR_CHUNK = 1 << 16  # edges per batched motion_valid call
# Lipschitz margins are stored as uint16 multiples of a quantum: the largest bound of any direction
# over this many (a margin loses less than one quantum, 1/4096 of the bound it is tested against;
# float32 margins took 2 bytes more per joint and node, 98 MB on the 1 deg thesis-lift lattice)
MARGIN_STEPS_PER_BOUND = 4096.0
MARGIN_SHRINK = 1e-12  # relative: covers the float64 rounding of the quantisation and of the test
_SCAN_ALL = np.zeros(0, dtype=np.int64)  # an empty node list: _edge_pass scans every node
PAIR_NODES = 1 << 16  # nodes per chunk of certify_safe_pairs
_E16 = np.zeros((1, 1), dtype=np.uint16)
_ONE = np.ones(1)
BUILD_THREADS: int | None = None  # None: one thread per available core (1: the serial build)
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def build_threads() -> int:
    """Threads for a build's node evaluation: :data:`BUILD_THREADS`, or the cores this process may use."""
    if BUILD_THREADS is not None:
        return max(1, int(BUILD_THREADS))
    return cores()


def map_chunks(fn: Any, starts: range, threads: int) -> list:
    """[fn(a) for a in starts], on ``threads`` threads when more than one (results in order): thread i
    takes every threads-th chunk from the i-th, on the process's shared pool (the caller's thread
    is one of them). An exception is raised once every thread has stopped."""
    if threads <= 1:
        return [fn(a) for a in starts]
    items = list(starts)

    def part(i: int) -> list:
        return [fn(a) for a in items[i::threads]]

    futures = [shared_pool().submit(part, i) for i in range(1, threads)]
    try:
        parts = [part(0)] + [f.result() for f in futures]
    except BaseException:
        for f in futures:
            f.cancel()
        wait(futures)
        raise
    out: list = [None] * len(items)
    for i, p in enumerate(parts):
        out[i::threads] = p
    return out


class _NodeRange:
    """The node indices 0 .. N-1 of a whole build, sliced into index arrays chunk by chunk."""

    def __init__(self, n: int) -> None:
        self.size = int(n)

    def __getitem__(self, s: slice) -> np.ndarray:
        return np.arange(*s.indices(self.size), dtype=np.int64)


class LatticeTimeout(Exception):
    """Raised inside a lattice build when the caller's deadline passes (planners turn it into a status)."""


def direction_steps(n: int, connectivity: str = "full") -> np.ndarray:
    """Neighbour steps, lexicographic; (D, n) int64.

    "full": all 3^n - 1 non-zero steps in {-1, 0, 1}^n; "axis": the 2n unit steps;
    "extended": every step in {-2, ..., 2}^n whose components have no common divisor
    (98 in 3-D, 16 in 2-D; a non-primitive step such as (2, 2, 0) is two (1, 1, 0) steps).
    In all, the step at index D - 1 - d is the negation of step d, and the second half
    (first non-zero component positive) are the "forward" directions.
    """
    if connectivity not in CONNECTIVITIES:
        raise ValueError(f"connectivity must be one of {CONNECTIVITIES}, got {connectivity!r}")
    r = 2 if connectivity == "extended" else 1
    steps = np.array(list(np.ndindex(*(2 * r + 1,) * n)), dtype=np.int64).reshape(-1, n) - r
    steps = steps[np.any(steps != 0, axis=1)]
    if connectivity == "axis":
        steps = steps[np.abs(steps).sum(axis=1) == 1]
    elif connectivity == "extended":
        steps = steps[np.gcd.reduce(np.abs(steps), axis=1) == 1]
    return steps


def edge_cost_kind(connectivity: str) -> str:
    """"exact" (closed-form integral per edge) for the extended stencil, else "trapezoid"."""
    return "exact" if connectivity == "extended" else "trapezoid"


def check_grid_memory(shape: tuple[int, ...], bytes_per_node: int, what: str) -> None:
    """Raise ValueError, before anything is allocated, when a grid would need more than MEMORY_LIMIT_BYTES."""
    N = int(np.prod(np.asarray(shape, dtype=np.int64)))
    need = N * int(bytes_per_node)
    if need > MEMORY_LIMIT_BYTES or N > MAX_LATTICE_NODES:
        cap = min(MEMORY_LIMIT_BYTES // int(bytes_per_node), MAX_LATTICE_NODES)
        raise ValueError(
            f"a {what} of {tuple(int(m) for m in shape)} = {N} nodes would need about {need / 2**30:.1f} GiB "
            f"({bytes_per_node} bytes per node); the limit is {MEMORY_LIMIT_BYTES / 2**30:g} GiB, "
            f"i.e. {cap} nodes: use a coarser resolution")


def lattice_bytes_per_node(n: int, n_directions: int) -> int:
    """Bytes per node of a lattice search: rate, flags, edge bits, build margins and the search's arrays.

    rate 8 + valid/evaluated 2 + ceil(D/8) edge bits + 4 n (uint16 torque and clearance
    margins while building) + the kernel's (g, rate, h) 24, parent 4, state 1, heap 12, heap position 4.
    """
    return 10 + (n_directions + 7) // 8 + 4 * n + 45


def lattice_shape(q_min: np.ndarray, q_max: np.ndarray, resolution_rad: float) -> tuple[int, ...]:
    """Nodes per axis: k = 0 .. floor((q_max - q_min) / delta), so every node is inside the bounds."""
    span = (np.asarray(q_max, float) - np.asarray(q_min, float)) / resolution_rad
    return tuple(int(x) for x in np.floor(span + 1e-9).astype(np.int64) + 1)


def lipschitz_supported(problem: Any) -> bool:
    """True when the problem uses the stock validity functions and known obstacle kinds."""
    if not isinstance(problem, Problem):
        return False
    cls = type(problem)
    for name in ("is_valid", "motion_valid", "torque_ok", "in_bounds", "link_clearances",
                 "collision_free", "clearance"):
        if getattr(cls, name) is not getattr(Problem, name):
            return False
    return all(type(ob) in (Circle, Box, Floor) for ob in problem.obstacles)


@dataclass
class Lattice:
    """A joint lattice of a problem, with (possibly partial) node and edge data.

    Attributes:
        problem: the problem.
        resolution_rad: delta, the spacing on every axis, rad.
        connectivity: "full" (3^n - 1 neighbours), "axis" (2n) or "extended" (see :func:`direction_steps`).
        shape: nodes per axis; node index = C-order flat index of the integer coordinates k.
        q_lo: (n,) configuration of node k = 0, rad (the lower joint bounds).
        steps: (D, n) neighbour steps; dir_offset (D,) index offsets; dir_length (D,) edge lengths, rad.
        valid: (N,) uint8, 1 for evaluated valid nodes.
        evaluated: (N,) uint8, 1 for nodes whose data has been computed (after a whole build, a read-only
            broadcast view of 1).
        rate: (N,) float64 node cost rate c(q), (N·m)^2 (0 where not evaluated or invalid).
        edge_bits: (N, ceil(D/8)) uint8 edge validity (see :class:`planners.grid.search_kernel.StrideGraph`).
        edge_check: "lipschitz" or "dense" (see the module docstring).
        stats: figures of the build (seconds, certified and densely checked edges).
        motion_check: ``f(qa, qb) -> (m,) bool`` for the edges the bound leaves; None (always, except
            in ``liftbench perf``'s reference measurement): ``problem.motion_valid``.
        edge_cost: "trapezoid" or "exact" (see :func:`edge_cost_kind`).
    """

    problem: Problem
    resolution_rad: float
    connectivity: str
    shape: tuple[int, ...]
    q_lo: np.ndarray
    steps: np.ndarray
    dir_offset: np.ndarray
    dir_length: np.ndarray
    valid: np.ndarray
    evaluated: np.ndarray
    rate: np.ndarray
    edge_bits: np.ndarray
    edge_check: str
    stats: dict[str, Any] = field(default_factory=dict)
    motion_check: Any = None
    edge_cost: str = "trapezoid"
    _tmarg: np.ndarray | None = None
    _cmarg: np.ndarray | None = None
    _tB: np.ndarray | None = None
    _tC: np.ndarray | None = None
    _cD: np.ndarray | None = None
    _tq: np.ndarray | None = None
    _cq: np.ndarray | None = None
    _vdata: Any = None
    _wt: np.ndarray | None = None

    # ------------------------------------------------------------------ geometry

    @property
    def n(self) -> int:
        return len(self.shape)

    @property
    def n_nodes(self) -> int:
        return int(self.rate.shape[0])

    @property
    def strides(self) -> np.ndarray:
        return np.array([int(np.prod(self.shape[i + 1:])) for i in range(self.n)], dtype=np.int64)

    def coords(self, idx: np.ndarray) -> np.ndarray:
        """Integer coordinates of node indices; (...,) -> (..., n) int64."""
        idx = np.asarray(idx, dtype=np.int64)
        return np.stack(np.unravel_index(idx, self.shape), axis=-1).astype(np.int64)

    def index(self, coords: np.ndarray) -> np.ndarray:
        """Node indices of integer coordinates; (..., n) -> (...)."""
        c = np.asarray(coords, dtype=np.int64)
        return c @ self.strides

    def config(self, idx: np.ndarray) -> np.ndarray:
        """Joint configurations of node indices, rad; (...,) -> (..., n): q = q_lo + k * delta."""
        idx = np.asarray(idx, dtype=np.int64)
        flat = np.ascontiguousarray(idx.reshape(-1))
        if flat.size and (flat.min() < 0 or flat.max() >= self.n_nodes):
            raise ValueError("node index outside the lattice")
        out = _node_configs(flat, np.asarray(self.shape, dtype=np.int64), self.q_lo, float(self.resolution_rad),
                            np.empty((flat.size, self.n)))
        return out.reshape(*idx.shape, self.n)

    def graph(self) -> StrideGraph:
        """The stride graph the search kernel runs on (shares this lattice's arrays)."""
        exact = None
        if self.edge_cost == "exact":
            exact = exact_edge_model(self.problem, self.shape, self.q_lo, self.resolution_rad, self.steps)
        return StrideGraph(self.rate, self.edge_bits, self.dir_offset, self.dir_length, exact)

    def segment_cost(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """Cost of straight segments by this lattice's edge rule (trapezoid or exact); (..., n) -> (...)."""
        qa, qb = np.broadcast_arrays(np.asarray(qa, float), np.asarray(qb, float))
        if self.edge_cost == "exact":
            return self.problem.segment_static_cost_exact(qa, qb)
        c0, c1 = self.problem.static_cost_rate(qa), self.problem.static_cost_rate(qb)
        return 0.5 * (c0 + c1) * np.linalg.norm(qb - qa, axis=-1)

    def edge_count(self) -> int:
        """Directed edges (each undirected edge counts twice)."""
        return int(_POPCOUNT[self.edge_bits].sum(dtype=np.int64))

    def nbytes(self) -> int:
        """Bytes of the arrays kept for the search (rate, validity flags, edge bits)."""
        ev = self.evaluated.nbytes if self.evaluated.strides[0] else 0  # a broadcast view holds nothing
        return int(self.rate.nbytes + self.valid.nbytes + ev + self.edge_bits.nbytes)

    def valid_fraction(self) -> float:
        ev = int(self.evaluated.sum(dtype=np.int64))
        return float(self.valid.sum(dtype=np.int64)) / ev if ev else 0.0

    # ------------------------------------------------------------------ evaluation

    def evaluate(self, nodes: np.ndarray | None = None, deadline: float | None = None) -> None:
        """Compute node data for ``nodes`` (all when None) not yet evaluated, then their edges.

        Edges are computed between a newly evaluated node and every evaluated neighbour,
        so evaluating a region and later a larger one gives the same bits as one build.
        """
        t0 = time.perf_counter()
        N = self.n_nodes
        if nodes is None and not self.evaluated.any():
            new = _NodeRange(N)  # a whole build: no array of N indices (8 bytes a node)
        elif nodes is None:
            new = np.flatnonzero(self.evaluated == 0)
        else:
            nodes = np.unique(np.asarray(nodes, dtype=np.int64).reshape(-1))
            if nodes.size and (nodes[0] < 0 or nodes[-1] >= N):
                raise ValueError("node index outside the lattice")
            new = nodes[self.evaluated[nodes] == 0]
        if new.size == 0:
            return
        lip = self.edge_check == "lipschitz"
        if lip and self._tmarg is None:
            self._alloc_margins()
        p = self.problem
        own_api = (type(p).is_valid is Problem.is_valid and type(p).static_cost_rate is Problem.static_cost_rate
                   and type(p).cost_rate_from is Problem.cost_rate_from and type(p).valid_from is Problem.valid_from)
        if own_api and self._vdata is None:
            vd = p.validity_data()
            if vd.compiled:  # stock obstacles only: the compiled node pass applies
                self._vdata = vd
                self._wt = np.ascontiguousarray(np.broadcast_to(np.asarray(p.torque_weight, float), (self.n,)))
        contiguous = isinstance(new, _NodeRange) or bool(new[-1] - new[0] + 1 == new.size)  # slices, not fancy indexing

        def chunk(a: int) -> None:
            if deadline is not None and time.perf_counter() > deadline:
                raise LatticeTimeout
            self._evaluate_chunk(new[a:a + NODE_CHUNK], contiguous, lip, own_api)

        starts = range(0, new.size, NODE_CHUNK)
        threads = min(build_threads(), len(starts) // 2) if own_api else 1
        # chunks are independent and numpy / the torque kernel release the GIL
        map_chunks(chunk, starts, threads)
        whole = isinstance(new, _NodeRange)
        if whole:
            # every node: a read-only view of one byte instead of N bytes of ones (16 MB at 1 deg); the
            # edge pass below then reads ``valid`` for "evaluated" (it asks only about valid nodes)
            self.evaluated = np.broadcast_to(np.uint8(1), (N,))
        else:
            self.evaluated[new] = 1
        ev = self.valid if whole else self.evaluated
        t_nodes = time.perf_counter() - t0

        full = new.size == N
        D = len(self.steps)
        forward = (np.arange(D) >= D // 2).astype(np.uint8)
        pend = np.zeros_like(self.edge_bits)
        empty = np.zeros((1, 1), dtype=np.uint16)
        tm = self._tmarg if lip else empty
        cm = self._cmarg if (lip and self._cmarg is not None) else empty
        tB = self._tB if lip else np.zeros((1, 1))
        tC = self._tC if lip else np.zeros((1, 1))
        cD = self._cD if (lip and self._cD is not None) else np.zeros((1, 1))
        tq = self._tq if lip else np.zeros(1)
        cq = self._cq if (lip and self._cq is not None) else np.zeros(1)
        use_clear = lip and self._cmarg is not None
        shape = np.asarray(self.shape, dtype=np.int64)
        if full and lip:
            # nodes whose margins exceed half the largest bound of any direction: an edge
            # between two of them is certified without looking at its direction (vectorised)
            # (compiled, node by node: no (N, n) temporaries at 16 M nodes)
            # (per joint the smaller of the two tests' thresholds: two nodes above it pass one of them)
            safe = _safe_nodes(self.valid, tm, tq, np.minimum(0.5 * tB.max(axis=0), tC.max(axis=0)), cm, cq,
                               0.5 * cD.max(axis=0), use_clear, np.empty(N, np.bool_))
            ncert = certify_safe_pairs(self, safe, forward)
            np.logical_not(safe, out=safe)
            unsafe = np.logical_and(self.valid.view(np.bool_), safe, out=safe)  # valid and not safe, in place
            is_new = unsafe.view(np.uint8)
            del safe, unsafe
            # the unsafe nodes are scanned through the mask (an index array would cost 8 bytes a node)
            nc, npend = _edge_pass(_SCAN_ALL, is_new, False, shape, self.steps, self.dir_offset, forward,
                                   self.valid, ev, tm, tq, tB, tC, cm, cq, cD, lip, use_clear,
                                   self.edge_bits, pend)
            ncert += nc
        else:
            is_new = np.zeros(1 if full else N, dtype=np.uint8)
            if not full:
                is_new[new] = 1
            todo = _SCAN_ALL if whole else new  # a whole build scans every node (no N-long index array)
            ncert, npend = _edge_pass(todo, is_new, full, shape, self.steps, self.dir_offset, forward,
                                      self.valid, ev, tm, tq, tB, tC, cm, cq, cD, lip, use_clear,
                                      self.edge_bits, pend)
        del is_new
        vs, ds = _extract_pending(pend, D, npend) if npend else (_SCAN_ALL, _SCAN_ALL)
        del pend
        ndense_ok = 0
        check = self.motion_check or p.motion_valid
        stock = own_api and self.motion_check is None
        starts = range(0, vs.size, PAIR_CHUNK)
        # the stock problem's compiled check releases the GIL: chunks on one thread per core, bits set
        # here in chunk order (each edge's verdict is its own, so the bits equal a serial build's)
        threads = min(build_threads(), len(starts)) if stock else 1
        ends = self._end_margins(vs, ds, threads, deadline) if stock and self._vdata is not None else None

        def dense(a: int) -> np.ndarray:
            if deadline is not None and time.perf_counter() > deadline:
                raise LatticeTimeout
            if ends is not None:  # the certified check from the ends' margins, computed once per node
                nodes, ia, ib, TM, CM, OK = ends
                b = min(a + PAIR_CHUNK, vs.size)
                qa, qb = self.config(nodes[ia[a:b]]), self.config(nodes[ib[a:b]])
                d = self._vdata
                verdict, witness = np.empty(b - a, np.int8), np.empty(b - a)
                motion_rows_ends(d.consts, d.kabs, d.lengths, d.lo, d.hi, qa, qb, TM, CM, OK, ia[a:b], ib[a:b],
                                 d.tol_m, d.tol_nm, verdict, witness)
                return verdict == VALID
            qa = self.config(vs[a:a + PAIR_CHUNK])
            qb = qa + self.steps[ds[a:a + PAIR_CHUNK]] * self.resolution_rad
            return np.asarray(check(qa, qb), dtype=bool)

        verdicts = map_chunks(dense, starts, threads)
        for a, ok in zip(starts, verdicts, strict=True):
            v, d = vs[a:a + PAIR_CHUNK], ds[a:a + PAIR_CHUNK]
            _set_bits(self.edge_bits, v[ok], d[ok], self.dir_offset, D)
            ndense_ok += int(ok.sum())
        st = self.stats
        st["nodes_evaluated"] = st.get("nodes_evaluated", 0) + int(new.size)
        st["edges_certified"] = st.get("edges_certified", 0) + int(ncert)
        st["edges_dense_checked"] = st.get("edges_dense_checked", 0) + int(npend)
        st["edges_dense_valid"] = st.get("edges_dense_valid", 0) + ndense_ok
        st["node_time_s"] = st.get("node_time_s", 0.0) + t_nodes
        st["build_time_s"] = st.get("build_time_s", 0.0) + time.perf_counter() - t0

    def _end_margins(self, vs: np.ndarray, ds: np.ndarray, threads: int, deadline: float | None) -> tuple:
        """The pending edges' end nodes and their exact margins, for the certified check of the stock problem:
        (nodes (k,) sorted, ia, ib: each edge's two ends as rows of them, torque margins TM (k, n) N·m,
        clearances CM (k, n) m, OK (k,) uint8), by :func:`planners.problem.motion.margin_rows` (the check's
        own evaluation) in chunks on the build's threads. Each edge runs from node vs to node vs + offset
        (both as :meth:`config` places them, as a path through the lattice does)."""
        us = vs + self.dir_offset[ds]
        mark = np.zeros(self.n_nodes, np.bool_)  # N bytes: the sorted set without np.unique's sort or hash
        mark[vs] = True
        mark[us] = True
        nodes = np.flatnonzero(mark)
        del mark
        ia = np.searchsorted(nodes, vs)
        ib = np.searchsorted(nodes, us)
        k, n = nodes.size, self.n
        TM, CM, OK = np.empty((k, n)), np.empty((k, n)), np.empty(k, np.uint8)
        c = self._vdata.consts

        def chunk(a: int) -> None:
            if deadline is not None and time.perf_counter() > deadline:
                raise LatticeTimeout
            b = min(a + NODE_CHUNK, k)
            margin_rows(c, self.config(nodes[a:b]), TM[a:b], CM[a:b], OK[a:b])

        starts = range(0, k, NODE_CHUNK)
        map_chunks(chunk, starts, max(1, min(threads, len(starts))))
        return nodes, ia, ib, TM, CM, OK

    def _evaluate_chunk(self, idx: np.ndarray, contiguous: bool, lip: bool, own_api: bool) -> None:
        """Node data of the nodes ``idx`` (sorted; a range when ``contiguous``): writes only their entries."""
        p = self.problem
        if own_api and self._vdata is not None:
            # the stock problem: the batched kernels, then one compiled pass for validity, rate and margins
            q = self.config(idx)
            tau = p.arm.static_torques(q)
            d = self._vdata
            has_clear = bool(p.obstacles)
            clear = d.clearances(q, False) if has_clear else tau
            m = len(idx)
            use_clear = lip and self._cmarg is not None
            if contiguous:
                sl = slice(int(idx[0]), int(idx[0]) + m)
                out = (self.valid[sl], self.rate[sl], self._tmarg[sl] if lip else _E16,
                       self._cmarg[sl] if use_clear else _E16)
            else:
                out = (np.empty(m, np.uint8), np.empty(m), np.empty((m, self.n), np.uint16) if lip else _E16,
                       np.empty((m, self.n), np.uint16) if use_clear else _E16)
            _eval_rows(q, tau, clear, has_clear, d.lo, d.hi, d.consts[1], self._wt, float(p.length_weight), lip,
                       self._tq if lip else _ONE, self._cq if use_clear else _ONE, use_clear, *out)
            if not contiguous:
                self.valid[idx], self.rate[idx] = out[0], out[1]
                if lip:
                    self._tmarg[idx] = out[2]
                if use_clear:
                    self._cmarg[idx] = out[3]
            return
        q = self.config(idx)
        if contiguous:
            idx = slice(int(idx[0]), int(idx[-1]) + 1)
        tau = p.arm.static_torques(q)
        clear = p.link_clearances(q, depth=False) if (p.obstacles and (lip or own_api)) else None
        if own_api:  # torques and clearances once per node, for validity, rate and margins alike
            ok = np.asarray(p.valid_from(q, tau, clear), dtype=bool)
            rate = p.cost_rate_from(tau)
        else:  # a Problem subclass with its own validity or cost: ask it
            ok = np.asarray(p.is_valid(q), dtype=bool)
            rate = p.static_cost_rate(q)
        self.valid[idx] = ok
        self.rate[idx] = np.where(ok, rate, 0.0)
        if lip:
            _store_quantized(self._tmarg, idx, p.tau_max - np.abs(tau), self._tq)
            if self._cmarg is not None:
                _store_quantized(self._cmarg, idx, clear, self._cq)

    def _alloc_margins(self) -> None:
        p = self.problem
        N, n = self.n_nodes, self.n
        # zeros: a node not evaluated yet has no margin (and its pages stay unallocated until written)
        self._tmarg = np.zeros((N, n), dtype=np.uint16)
        dq = self.steps * self.resolution_rad
        dphi = np.abs(np.cumsum(dq, axis=1))  # (D, n)
        k = np.abs(p.arm.gravity_coefficients())
        B = np.flip(np.cumsum(np.flip(k * dphi, axis=1), axis=1), axis=1)  # sum_{j >= i}
        self._tB = B * (1 + 1e-9) + 1e-9
        C = 0.125 * np.flip(np.cumsum(np.flip(k * dphi * dphi, axis=1), axis=1), axis=1)
        self._tC = C * (1 + 1e-9) + 1e-9
        self._tq = self._tB.max(axis=0) / MARGIN_STEPS_PER_BOUND
        if p.obstacles:
            self._cmarg = np.zeros((N, n), dtype=np.uint16)
            L = np.asarray(p.arm.lengths)
            Dl = np.cumsum(L * dphi, axis=1)  # sum_{l' <= l}
            self._cD = Dl * (1 + 1e-9) + 1e-12
            self._cq = self._cD.max(axis=0) / MARGIN_STEPS_PER_BOUND

    def release_build_arrays(self) -> None:
        """Drop the per-node margins (needed only while edges are still being computed)."""
        self._tmarg = None
        self._cmarg = None

    # ------------------------------------------------------------------ queries

    def nearest_valid(self, q: np.ndarray, deadline: float | None = None) -> int:
        """Index of the valid node nearest to q (Euclidean, ties to the lower index); -1 if none.

        Searches growing boxes of nodes around the rounded coordinates, evaluating them
        if needed, and stops once no node outside the box can be nearer.
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        m = np.asarray(self.shape)
        kr = np.clip(np.rint((q - self.q_lo) / self.resolution_rad), 0, m - 1).astype(np.int64)
        r = 0
        while True:
            lo = np.maximum(kr - r, 0)
            hi = np.minimum(kr + r, m - 1)
            grids = np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij")
            idx = np.sort(self.index(np.stack([gr.ravel() for gr in grids], axis=-1)))
            self.evaluate(idx, deadline=deadline)
            cand = idx[self.valid[idx] == 1]
            whole = bool(np.all(lo == 0) and np.all(hi == m - 1))
            if cand.size:
                d = np.linalg.norm(self.config(cand) - q, axis=1)
                best = int(np.argmin(d))  # argmin picks the first: cand is sorted, so the lower index
                bound = np.inf
                for a in range(self.n):
                    if lo[a] > 0:
                        bound = min(bound, q[a] - (self.q_lo[a] + (lo[a] - 1) * self.resolution_rad))
                    if hi[a] < m[a] - 1:
                        bound = min(bound, self.q_lo[a] + (hi[a] + 1) * self.resolution_rad - q[a])
                if d[best] < bound or whole:
                    return int(cand[best])
            elif whole:
                return -1
            r = max(1, 2 * r)


def build_lattice(
    problem: Problem,
    resolution_rad: float,
    connectivity: str = "full",
    *,
    evaluate: bool = True,
    edge_check: str = "auto",
    deadline: float | None = None,
    motion_check: Any = None,
) -> Lattice:
    """The lattice of ``problem`` at spacing ``resolution_rad``.

    Args:
        problem: the problem (bounds, validity, cost rate).
        resolution_rad: node spacing, rad (> 0).
        connectivity: "full" (3^n - 1 neighbours), "axis" (2n) or "extended" (see :func:`direction_steps`).
        evaluate: compute every node and edge now (else call :meth:`Lattice.evaluate` on regions).
        edge_check: "auto" (lipschitz when supported), "lipschitz" or "dense".
        deadline: ``time.perf_counter()`` value after which :class:`LatticeTimeout` is raised.
        motion_check: see :class:`Lattice` (for measurement only; None is the problem's certified check).
    """
    if not (resolution_rad > 0):
        raise ValueError(f"resolution must be > 0, got {resolution_rad!r}")
    if connectivity not in CONNECTIVITIES:
        raise ValueError(f"connectivity must be one of {CONNECTIVITIES}, got {connectivity!r}")
    if edge_check == "auto":
        edge_check = "lipschitz" if lipschitz_supported(problem) else "dense"
    elif edge_check == "lipschitz" and not lipschitz_supported(problem):
        raise ValueError("edge_check='lipschitz' needs a stock Problem with circle/box/floor obstacles")
    elif edge_check not in ("lipschitz", "dense"):
        raise ValueError(f"edge_check must be 'auto', 'lipschitz' or 'dense', got {edge_check!r}")
    if edge_cost_kind(connectivity) == "exact" and isinstance(problem, Problem) and (
            type(problem).static_cost_rate is not Problem.static_cost_rate
            or type(problem).cost_rate_from is not Problem.cost_rate_from):
        raise ValueError(f"connectivity {connectivity!r} costs edges by the closed form of the stock static "
                         f"objective; {type(problem).__name__} overrides the cost rate")
    t0 = time.perf_counter()
    shape = lattice_shape(problem.q_min, problem.q_max, resolution_rad)
    N = int(np.prod(shape, dtype=np.int64))
    n = len(shape)
    steps = direction_steps(n, connectivity)
    check_grid_memory(shape, lattice_bytes_per_node(n, len(steps)), f"{connectivity} lattice")
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(n)], dtype=np.int64)
    D = len(steps)
    lat = Lattice(
        problem=problem, resolution_rad=float(resolution_rad), connectivity=connectivity, shape=shape,
        q_lo=np.asarray(problem.q_min, dtype=float).copy(), steps=steps, dir_offset=steps @ strides,
        dir_length=np.linalg.norm(steps, axis=1) * float(resolution_rad),
        valid=np.zeros(N, np.uint8), evaluated=np.zeros(N, np.uint8), rate=np.zeros(N),
        edge_bits=np.zeros((N, (D + 7) // 8), np.uint8), edge_check=edge_check, motion_check=motion_check,
        edge_cost=edge_cost_kind(connectivity),
    )
    if evaluate:
        lat.evaluate(None, deadline=deadline)
        lat.release_build_arrays()
    lat.stats["build_time_s"] = time.perf_counter() - t0
    return lat


def certify_safe_pairs(lat: Lattice, safe: np.ndarray, forward: np.ndarray) -> int:
    """Set the edge bits of every neighbouring pair of safe nodes; returns the pairs (counted once, by
    their ``forward`` direction). Compiled, each node setting only its own bits (for every direction
    d with d or its opposite D - 1 - d forward), so chunks of nodes run on the build's threads with no
    shared bytes: the bits equal a serial pass's (measured 0.64 -> 0.1 s on the 98-direction stencil
    at 2 deg, where numpy slices per direction wrote 13-byte strided views)."""
    N = lat.n_nodes
    safe_u8 = np.ascontiguousarray(safe).view(np.uint8)
    shape = np.asarray(lat.shape, dtype=np.int64)
    fwd = np.ascontiguousarray(forward, dtype=np.uint8)
    starts = range(0, N, PAIR_NODES)

    def chunk(a: int) -> int:
        return int(_safe_pair_bits(safe_u8, shape, lat.steps, lat.dir_offset, fwd, lat.edge_bits, a,
                                   min(a + PAIR_NODES, N)))

    return sum(map_chunks(chunk, starts, min(build_threads(), len(starts))))


@njit(cache=True, inline="always")
def step_coords(coord, shape):  # pragma: no cover - compiled
    """C-order coordinates ``coord`` (n,) of a node moved to the next node (an odometer: the last axis
    counts up and carries into the one before); the grid's every walk in node order uses this."""
    a = shape.shape[0] - 1
    coord[a] += 1
    while a > 0 and coord[a] == shape[a]:
        coord[a] = 0
        a -= 1
        coord[a] += 1


@njit(cache=True)
def _coords_of(v, shape, reach, coord):  # pragma: no cover - compiled
    """C-order coordinates of node v into coord; whether every coordinate is ``reach`` from the faces."""
    r = v
    interior = True
    for a in range(shape.shape[0] - 1, -1, -1):
        c = r % shape[a]
        coord[a] = c
        r //= shape[a]
        if c < reach or c > shape[a] - 1 - reach:
            interior = False
    return interior


@njit(cache=True)
def _inside(coord, steps, d, shape):  # pragma: no cover - compiled
    """Whether the node at coord + steps[d] lies in the grid."""
    ok = True
    for a in range(shape.shape[0]):
        c = coord[a] + steps[d, a]
        if c < 0 or c >= shape[a]:
            ok = False
    return ok


@njit(cache=True, nogil=True, boundscheck=False)
def _safe_pair_bits(safe, shape, steps, offs, forward, bits, lo, hi):  # pragma: no cover - compiled
    """For v in [lo, hi): bit d of v for every neighbour v + offs[d] (inside the grid) when both are
    safe (``safe`` 0 / 1) and d or its opposite is forward; returns the pairs counted by their forward direction.

    Row by row (the last axis): for each direction, one pass along the row's span whose neighbour is
    inside, ``m[i] |= (safe[v] & safe[v + off]) << d`` into the row's 64-bit masks (contiguous, so the
    compiler vectorises it), then the masks' bytes into ``bits``: 6x (26
    directions) and 8x (98) faster than node by node, direction by direction through the bytes, on the
    thesis-lift lattice at 5, 3 and 2 deg, the same bits and count (tested against numpy slices).
    """
    n = shape.shape[0]
    D = steps.shape[0]
    nb = bits.shape[1]
    U = np.uint64  # unsigned indices: no negative-index wraparound in the inner loops
    L = shape[n - 1]
    dirs = np.empty(D, np.int64)
    nd = 0
    for d in range(D):
        if forward[d] != 0 or forward[D - 1 - d] != 0:
            dirs[nd] = d
            nd += 1
    W = (D + 63) // 64
    m = np.zeros((W, L), np.uint64)  # m[w, i]: bits of directions 64 w .. 64 w + 63 of the row's node i
    coord = np.zeros(n, np.int64)
    count = 0
    row = lo // L
    while row * L < hi:
        v0 = row * L
        a0 = max(lo - v0, 0)
        b0 = min(hi - v0, L)
        r = row
        for a in range(n - 2, -1, -1):
            coord[a] = r % shape[a]
            r //= shape[a]
        for w in range(W):
            for i in range(a0, b0):
                m[w, i] = 0
        for k in range(nd):
            d = dirs[k]
            inside = True
            for a in range(n - 1):
                c = coord[a] + steps[d, a]
                if c < 0 or c >= shape[a]:
                    inside = False
            if not inside:
                continue
            sd = steps[d, n - 1]
            ia = max(a0, -sd)
            ib = min(b0, L - sd)
            off = offs[d]
            mw = m[d >> 6]
            sh = U(d & 63)
            cnt = U(0)
            for i in range(ia, ib):
                s = U(safe[U(v0 + i)] & safe[U(v0 + i + off)])
                mw[U(i)] |= s << sh
                cnt += s
            if forward[d] != 0:
                count += cnt
        for i in range(a0, b0):
            v = v0 + i
            for b in range(nb):
                bits[v, b] |= np.uint8((m[b >> 3, i] >> U(8 * (b & 7))) & U(255))
        row += 1
    return count


def _store_quantized(dest: np.ndarray, idx: slice | np.ndarray, x: np.ndarray, quantum: np.ndarray) -> None:
    """dest[idx] = margins x (m, n) as whole numbers of ``quantum`` (n,), rounded down (see
    :func:`_quantize_into`; compiled, in place for a slice)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if isinstance(idx, slice):
        _quantize_into(x, quantum, dest[idx])
    else:
        dest[idx] = _quantize_into(x, quantum, np.empty(x.shape, np.uint16))


# ----------------------------------------------------------------------------- compiled helpers


def range_configs(start: int, stop: int, shape: tuple[int, ...], q_lo: np.ndarray, h: float) -> np.ndarray:
    """Configurations (stop - start, n), rad, of the nodes start .. stop - 1 of the C-order grid q_lo + k h
    of ``shape`` (:func:`_node_configs`: the floats of q_lo + k h, without numpy's unravel_index)."""
    return _node_configs(np.arange(start, stop, dtype=np.int64), np.asarray(shape, dtype=np.int64),
                         np.ascontiguousarray(q_lo, dtype=np.float64), float(h), np.empty((stop - start, len(shape))))


@njit(cache=True, nogil=True)
def _node_configs(idx, shape, q_lo, delta, out):
    """out[i] = q_lo + k(idx[i]) * delta, k the C-order coordinates of the node index; (m,) -> (m, n).

    A run of consecutive indices (a build's chunks) steps the coordinates like an odometer instead of
    dividing by the shape for each node; the same coordinates, so the same floats."""
    n = shape.shape[0]
    coord = np.zeros(n, np.int64)
    prev = -2
    for i in range(idx.shape[0]):
        r = idx[i]
        if r == prev + 1:
            step_coords(coord, shape)
        else:
            _coords_of(r, shape, 0, coord)
        prev = r
        for a in range(n):
            out[i, a] = q_lo[a] + np.float64(coord[a]) * delta
    return out


@njit(cache=True, nogil=True)
def _safe_nodes(valid, tmarg, tq, tlim, cmarg, cq, clim, use_clear, out):
    """out[v] = valid[v] and every torque margin > tlim (and every clearance > clim); (N,) bool."""
    for v in range(valid.shape[0]):
        ok = valid[v] != 0
        if ok:
            for i in range(tlim.shape[0]):
                if not (np.float64(tmarg[v, i]) * tq[i] > tlim[i]):
                    ok = False
                    break
        if ok and use_clear:
            for i in range(clim.shape[0]):
                if not (np.float64(cmarg[v, i]) * cq[i] > clim[i]):
                    ok = False
                    break
        out[v] = ok
    return out


@njit(cache=True, nogil=True)
def _eval_rows(Q, TAU, CLEAR, has_clear, lo, hi, tau_max, wt, lw, lip, tq, cq, use_clear, valid, rate, tmarg,
               cmarg):  # pragma: no cover - compiled
    """Node data of a chunk from its configurations Q, static torques TAU and link clearances CLEAR
    (m, n each; CLEAR read only when ``has_clear``): valid (m,) uint8 by :func:`valid_row` (the rule
    of ``Problem.valid_from``), rate (m,) by :func:`cost_rate_row` (0 where invalid) and, with
    ``lip``, the quantized margins tmarg, cmarg (m, n) uint16 (:func:`_quantize`)."""
    m, n = Q.shape
    for r in range(m):
        ok = valid_row(lo, hi, tau_max, Q, TAU, CLEAR, r, has_clear)
        valid[r] = 1 if ok else 0
        rate[r] = cost_rate_row(TAU, r, wt, lw) if ok else 0.0
        if lip:
            for j in range(n):
                tmarg[r, j] = _quantize(tau_max[j] - abs(TAU[r, j]), tq[j])
                if use_clear:
                    cmarg[r, j] = _quantize(CLEAR[r, j], cq[j])


@njit(cache=True, inline="always")
def _quantize(x, quantum):  # pragma: no cover - compiled
    """floor(x / quantum * (1 - MARGIN_SHRINK)) in [0, 65535] as uint16 (0 for x <= 0 or nan)."""
    r = x / quantum * (1.0 - MARGIN_SHRINK)
    r = min(r, 65535.0) if r > 0.0 else 0.0  # (one return: see motion.valid_row on numba and early returns)
    return np.uint16(np.floor(r))


@njit(cache=True, nogil=True)
def _quantize_into(x, quantum, out):
    """out[i, j] = floor(x[i, j] / quantum[j] * (1 - MARGIN_SHRINK)) in [0, 65535] (0 for x <= 0 or nan).

    So out * quantum <= x: a margin only shrinks by its storage (by less than one quantum, plus the
    relative MARGIN_SHRINK that covers the float64 rounding of the division and of the product the
    edge test forms); margins beyond 65535 quanta are stored as 65535, which is also smaller.
    """
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            out[i, j] = _quantize(x[i, j], quantum[j])
    return out


@njit(cache=True)
def _edge_pass(todo, is_new, full, shape, steps, offs, forward, valid, evaluated, tmarg, tq, tB, tC, cmarg, cq, cD,
               use_lip, use_clear, bits, pend):
    """Certify edges by the Lipschitz test, or mark them pending for a dense check.

    ``todo``: the nodes to visit, or an empty array: every node (``full``) or every v with ``is_new[v]``.
    Each unordered pair is handled once: from the new node when the other is old, else
    from the node whose direction is a forward one (``full``: every node is new and
    evaluated, so only forward directions are visited). Margins are whole numbers of the
    quanta ``tq``, ``cq`` (:func:`_quantize_into`). Returns (certified, pending).
    """
    n = shape.shape[0]
    D = steps.shape[0]
    reach = max(1, np.max(np.abs(steps)))  # nodes this far from every face have all neighbours inside
    coord = np.empty(n, np.int64)
    ncert = 0
    npend = 0
    scan = todo.shape[0] == 0
    count = valid.shape[0] if scan else todo.shape[0]
    for ii in range(count):
        if scan:
            if not full:
                if is_new[ii] == 0:
                    continue
            v = ii
        else:
            v = todo[ii]
        if valid[v] == 0:
            continue
        interior = _coords_of(v, shape, reach, coord)
        for d in range(D):
            if full and forward[d] == 0:
                continue
            if not interior and not _inside(coord, steps, d, shape):
                continue
            u = v + offs[d]
            if valid[u] == 0:
                continue
            if not full:
                if evaluated[u] == 0:
                    continue
                if is_new[u] == 1 and forward[d] == 0:
                    continue
            certain = use_lip
            if use_lip:
                for i in range(n):
                    mv = np.float64(tmarg[v, i])
                    mu = np.float64(tmarg[u, i])
                    if (mv + mu) * tq[i] <= tB[d, i] and min(mv, mu) * tq[i] <= tC[d, i]:
                        certain = False
                        break
                if certain and use_clear:
                    for i in range(n):
                        if (np.float64(cmarg[v, i]) + np.float64(cmarg[u, i])) * cq[i] <= cD[d, i]:
                            certain = False
                            break
            if certain:
                o = D - 1 - d
                bits[v, d >> 3] |= np.uint8(1 << (d & 7))
                bits[u, o >> 3] |= np.uint8(1 << (o & 7))
                ncert += 1
            else:
                pend[v, d >> 3] |= np.uint8(1 << (d & 7))
                npend += 1
    return ncert, npend


@njit(cache=True)
def _extract_pending(pend, D, count):
    vs = np.empty(count, np.int64)
    ds = np.empty(count, np.int64)
    k = 0
    nb = pend.shape[1]
    for v in range(pend.shape[0]):
        for byte in range(nb):
            b8 = pend[v, byte]
            if b8 == 0:
                continue
            for bit in range(8):
                if (b8 >> bit) & 1:
                    d = byte * 8 + bit
                    if d < D and k < count:
                        vs[k] = v
                        ds[k] = d
                        k += 1
    return vs[:k], ds[:k]


@njit(cache=True)
def _set_bits(bits, vs, ds, offs, D):
    for i in range(vs.shape[0]):
        v = vs[i]
        d = ds[i]
        u = v + offs[d]
        o = D - 1 - d
        bits[v, d >> 3] |= np.uint8(1 << (d & 7))
        bits[u, o >> 3] |= np.uint8(1 << (o & 7))


@njit(cache=True)
def abstract_bits(bits, valid, shape, steps, block, ashape, tmap, abits):
    """OR every fine edge bit into a block abstraction of the lattice.

    Fine node v with coordinates k maps to the abstract node with coordinates k // block
    (C order over ``ashape``). A fine edge v -> u whose ends map to different abstract
    nodes sets, at the abstract node of v, the bit of the abstract step
    S = (k_u // block) - (k_v // block), which lies in {-1, 0, 1}^n: ``tmap[t]`` is that
    step's direction index for its ternary code t = sum_a (S_a + 1) 3^(n-1-a).
    ``abits`` is the (N_abstract, nbytes) output.
    """
    n = shape.shape[0]
    nbytes = bits.shape[1]
    D = steps.shape[0]
    lo_edge = np.empty(n, np.bool_)
    hi_edge = np.empty(n, np.bool_)
    for v in range(bits.shape[0]):
        if valid[v] == 0:
            continue
        r = v
        A = 0
        mult = 1
        crosses = False
        for a in range(n - 1, -1, -1):
            c = r % shape[a]
            r //= shape[a]
            q = c // block[a]
            A += q * mult
            mult *= ashape[a]
            w = c - q * block[a]
            lo_edge[a] = w == 0
            hi_edge[a] = w == block[a] - 1
            if lo_edge[a] or hi_edge[a]:
                crosses = True
        if not crosses:
            continue  # inside its block on every axis: every edge stays in the block
        for byte in range(nbytes):
            b8 = bits[v, byte]
            d = byte * 8
            while b8 != 0 and d < D:
                if b8 & 1:
                    t = 0
                    moved = False
                    for a in range(n):
                        s = steps[d, a]
                        S = 0
                        if s > 0 and hi_edge[a]:
                            S = 1
                        elif s < 0 and lo_edge[a]:
                            S = -1
                        if S != 0:
                            moved = True
                        t = 3 * t + S + 1
                    if moved:
                        e = tmap[t]
                        if e >= 0:
                            abits[A, e >> 3] |= np.uint8(1 << (e & 7))
                b8 >>= 1
                d += 1


@njit(cache=True)
def mark_boxes(shape, cells, w, out):
    """Set out[v] = 1 for every node within Chebyshev distance w of any cell ((m, n) coordinates)."""
    n = shape.shape[0]
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    c = np.empty(n, np.int64)
    for i in range(cells.shape[0]):
        for a in range(n):
            lo[a] = max(cells[i, a] - w, 0)
            hi[a] = min(cells[i, a] + w, shape[a] - 1)
            c[a] = lo[a]
        while True:
            v = 0
            for a in range(n):
                v = v * shape[a] + c[a]
            out[v] = 1
            a = n - 1
            while a >= 0:
                c[a] += 1
                if c[a] <= hi[a]:
                    break
                c[a] = lo[a]
                a -= 1
            if a < 0:
                break


def warmup() -> float:
    """Compile (or load from numba's cache) the search kernel, the lattice's helpers and the motion check;
    returns seconds.

    Call once before timing the lattice planners, so that JIT compilation is not counted as planning.
    """
    from planners.problem import motion

    t0 = time.perf_counter()
    search_kernel.warmup()
    warmup_helpers()
    motion.warmup()  # the certified motion check of the edges the bound leaves
    return time.perf_counter() - t0


def warmup_helpers() -> None:
    """Compile the lattice's numba helpers on a tiny input (part of :func:`warmup`)."""
    from dynamics._kernels import warmup as torque_warmup

    torque_warmup()  # node evaluation and motion checks: the static torques, serial and parallel
    shape = np.array([3, 3], dtype=np.int64)
    steps = direction_steps(2)
    offs = steps @ np.array([3, 1])
    N, D = 9, len(steps)
    valid = np.ones(N, np.uint8)
    bits = np.zeros((N, 1), np.uint8)
    pend = np.zeros((N, 1), np.uint8)
    u16 = np.ones((N, 2), np.uint16)
    f64 = np.zeros((D, 2))
    q = np.ones(2)
    fwd = (np.arange(D) >= D // 2).astype(np.uint8)
    todo = np.arange(N, dtype=np.int64)
    for full in (True, False):
        for td in (todo, _SCAN_ALL):
            _edge_pass(td, valid, full, shape, steps, offs, fwd, valid, valid, u16, q, f64, f64, u16, q, f64, True,
                       True, bits, pend)
    _edge_pass(todo, valid, True, shape, steps, offs, fwd, valid, valid, np.zeros((1, 1), np.uint16), np.zeros(1),
               np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1), np.uint16), np.zeros(1), np.zeros((1, 1)), False,
               False, bits, pend)
    vs, ds = _extract_pending(pend, D, 0)
    _set_bits(bits, vs, ds, offs, D)
    abstract_bits(bits, valid, shape, steps, np.array([3, 1]), np.array([1, 3]), np.zeros(9, np.int64) - 1,
                  np.zeros((3, 1), np.uint8))
    mark_boxes(shape, np.zeros((1, 2), np.int64), 1, np.zeros(N, np.uint8))
    _node_configs(todo, shape, np.zeros(2), 0.1, np.empty((N, 2)))
    _quantize_into(np.zeros((N, 2)), q, u16)
    qq = np.zeros((N, 2))
    for lip_ in (True, False):
        for has in (True, False):
            _eval_rows(qq, qq, qq, has, np.full(2, -1.0), np.ones(2), np.ones(2), np.ones(2), 0.0, lip_, q, q, has,
                       np.empty(N, np.uint8), np.empty(N), u16.copy(), u16.copy())
    _safe_nodes(valid, u16, q, np.zeros(2), u16, q, np.zeros(2), True, np.empty(N, np.bool_))

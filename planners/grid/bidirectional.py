"""Bidirectional Dijkstra on a stride graph: a forward search from the start nodes and a backward one
from the goal nodes, on two cores at once, exact on the lattice.

Each half is the kernel of :mod:`planners.grid.search_kernel` (the same compiled expansion loop,
with no goal), run for ``ROUND`` expansions per round; the rounds are separated by barriers (the two
threads hand off by spinning, :class:`planners.grid.threads.Lockstep`: on this VM a thread woken from
the pool's queue took 0.1 ms or more, four times per round; the 1 deg search 1.09x, 2 deg 0.96-1.04x,
the old and the new hand-off alternating in one process, 3-10 rounds). A
*meeting* is a node reached by both halves, or an edge (x, y) with x reached forward and y
backward; its cost g_f(x) [+ w(x, y)] + g_b(y) is the cost of a real path start -> x -> y -> goal.
mu is the cheapest meeting found.

Why it is exact (Goldberg and Harrelson's stopping rule, "Computing the shortest path: A* search
meets graph theory", SODA 2005, sec. 3): the search stops once top_f + top_b >= mu, where top_f,
top_b are the smallest keys on the two OPEN lists. Every node z of an optimal path of cost d < mu
would have d_f(z) + d_b(z) = d < top_f + top_b, so d_f(z) < top_f (z settled forward) or
d_b(z) < top_b (settled backward); walking the path there is an edge (x, y) with x settled
forward and y settled backward (or a start or goal node settled by the other half, a node
meeting). Whichever of x, y was settled last saw the other's final g when it was scanned, so
mu <= d: a contradiction. Edge costs are >= 0 and symmetric (the trapezoid exactly, the
closed form up to rounding: the two directions compute the same integral from different ends).

Scanning for meetings while the other half writes its g would be a data race (a scan could miss
a value written in the same instant by the other core). So the settled nodes of a round are
scanned in the next round's *scan phase*, when neither half writes: every value read is one
written before the barrier, and the result (meeting, path, counts) is the same on every run.
The stopping test of round r uses the tops from the end of round r - 1, whose settled nodes have
all been scanned by then.

The returned cost is recomputed along the path in the forward direction by the kernel's own
formula in the kernel's order, so it is bit for bit what the forward search gives for that path.

Memory: two sets of per-node arrays. On lattices of
:data:`planners.grid.search_kernel.COMPACT_NODES` nodes and more (g, the heap position and the
parent's direction, 13 bytes per node) each half's arrays are committed by the system only where
that half reaches (:func:`planners.grid.search_kernel.lazy_state`: blocks of 1024 nodes initialised
when first reached), so two halves that meet in the middle take about what one forward search takes.
On the 1 deg thesis-lift lattice (16.4 M nodes) each half initialises 47 % of the blocks: the plan's
peak resident memory is 618-630 MB against 884 MB with both halves' arrays initialised whole (679 MB
for the forward search; the figures after ``pandas`` became a lazy import, 61 MB less, except the
last two), and the solve takes 4.3-9.2 s (median 7.3 s over 18 plans on this VM) against 8.6-11.4 s
forward. At the end the backward
half's arrays are dropped and the forward half's unreached blocks initialised, so the returned g,
pos and parent hold the state everywhere.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from planners.grid import search_kernel as sk
from planners.grid.exact_edges import node_edge_costs, thread_copy
from planners.grid.search_kernel import TOUCH_SHIFT, SearchResult, StrideGraph, trapezoid
from planners.grid.threads import Lockstep, cores, shared_pool

ROUND = 8192  # expansions per half and round (two barriers per round, about 0.1 ms)
MIN_NODES = 1 << 15  # below this the forward search is as fast (a few rounds' overhead)
SEARCH_DIRECTIONS = ("auto", "forward", "bidirectional")

def reverse_directions(dir_offset: np.ndarray) -> np.ndarray | None:
    """(D,) int64: the index of the opposite direction of each direction, or None when the offsets
    do not determine it (an offset repeated, or a direction without its opposite)."""
    off = np.asarray(dir_offset, dtype=np.int64)
    if len(np.unique(off)) != len(off):
        return None
    where = {int(o): d for d, o in enumerate(off)}
    rev = [where.get(-int(o), -1) for o in off]
    return None if min(rev, default=0) < 0 else np.asarray(rev, dtype=np.int64)


def use_bidirectional(graph: StrideGraph, direction: str = "auto") -> bool:
    """Whether ``dijkstra`` searches from both ends (``direction``: one of :data:`SEARCH_DIRECTIONS`).

    "auto": on lattices of :data:`MIN_NODES` nodes and more when the offsets determine the opposite
    directions; "bidirectional" whenever those do; "forward" never.
    """
    if direction not in SEARCH_DIRECTIONS:
        raise ValueError(f"search_direction must be one of {', '.join(SEARCH_DIRECTIONS)}, got {direction!r}")
    if direction == "forward" or reverse_directions(graph.dir_offset) is None:
        return False
    if direction == "bidirectional":
        return True
    return graph.n_nodes >= MIN_NODES


def reach_offsets(dir_offset: np.ndarray) -> np.ndarray:
    """The block offsets j such that a node of block k has itself or a neighbour in block k + j
    (blocks of ``2**TOUCH_SHIFT`` consecutive nodes): every floor((o + i) / 2**TOUCH_SHIFT) over the
    offsets o (and 0) and 0 <= i < 2**TOUCH_SHIFT, which are the two ends' blocks."""
    o = np.concatenate([[0], np.asarray(dir_offset, dtype=np.int64)])
    size = 1 << TOUCH_SHIFT
    return np.unique(np.concatenate([o >> TOUCH_SHIFT, (o + size - 1) >> TOUCH_SHIFT]))


@njit(cache=True, nogil=True)
def _dilate(touched, seen, reach, offsets):  # pragma: no cover - compiled
    """For every block newly set in ``touched`` (not yet in ``seen``): mark in ``reach`` the blocks
    whose nodes have a node of it as themselves or a neighbour (block b - j for each offset j)."""
    nb = touched.shape[0]
    for b in range(nb):
        if touched[b] != 0 and seen[b] == 0:
            seen[b] = 1
            for i in range(offsets.shape[0]):
                k = b - offsets[i]
                if 0 <= k < nb:
                    reach[k] = 1


@njit(cache=True, nogil=True)
def _meet(settled, n, nd, rate, bits, dir_off, dir_len, exact, g_other, touched_other, reach_other,
          best):  # pragma: no cover - compiled
    """Scan the first n settled nodes for meetings with the other half's g; best = [mu, x, y, d]
    (x this half's node, y the other's, d the direction x -> y, -1 for a node meeting) is lowered
    in place. ``touched_other`` (the other half's block map, see ``_run``) skips the reads of g
    in blocks the other half never reached (most of them: a 32 kB map instead of a 17 MB array), and
    ``reach_other`` (the same map dilated by the neighbourhood, :func:`_dilate`) skips a node none
    of whose neighbours lies in such a block on one byte (most nodes until the halves meet)."""
    nbytes = bits.shape[1]
    for i in range(n):
        v = settled[i]
        if reach_other[v >> TOUCH_SHIFT] == 0:
            continue
        gv = nd[v, 0]
        if not (gv < best[0]):
            continue  # edge costs are >= 0: no meeting through v beats mu
        go = g_other[v] if touched_other[v >> TOUCH_SHIFT] != 0 else np.inf
        if gv + go < best[0]:
            best[0] = gv + go
            best[1] = v
            best[2] = v
            best[3] = -1
        if rate is None:
            rv = nd[v, 1]
        else:
            rv = rate[v]
        ecost = dir_len  # (unused without an exact model; typed like the cost buffer)
        costed = False
        for byte in range(nbytes):
            b8 = bits[v, byte]
            d = byte * 8
            while b8 != 0:
                if b8 & 1:
                    u = v + dir_off[d]
                    if touched_other[u >> TOUCH_SHIFT] == 0:
                        go = np.inf
                    else:
                        go = g_other[u]
                    if gv + go < best[0]:
                        if exact is None:
                            if rate is None:
                                ru = nd[u, 1]
                            else:
                                ru = rate[u]
                            w = trapezoid(rv, ru, dir_len[d])
                        else:
                            if not costed:
                                ecost = node_edge_costs(v, exact)  # the kernel's own costs of v's edges
                                costed = True
                            w = ecost[d]
                        c = gv + w + go
                        if c < best[0]:
                            best[0] = c
                            best[1] = v
                            best[2] = u
                            best[3] = d
                b8 >>= 1
                d += 1


@njit(cache=True)
def _path_cost(path, dirs, g0, rates, dir_len, exact):  # pragma: no cover - compiled
    """g along ``path`` (steps in directions ``dirs``) from g0, by the forward kernel's formula and order."""
    g = g0
    for i in range(path.shape[0] - 1):
        v = path[i]
        d = dirs[i]
        if exact is None:
            g = g + trapezoid(rates[v], rates[path[i + 1]], dir_len[d])
        else:
            g = g + node_edge_costs(v, exact)[d]
    return g


class _Half:
    """One direction's search state (the arrays of :func:`planners.grid.search_kernel.search`)."""

    def __init__(self, graph: StrideGraph, sources: np.ndarray, costs: np.ndarray, exact: tuple | None) -> None:
        N = graph.n_nodes
        self.graph = graph
        compact = sk.use_compact(graph)
        self.pdt = np.uint8 if len(graph.dir_offset) < 255 else np.uint16
        self.pnone = int(np.iinfo(self.pdt).max)
        self.fresh = None
        self.rate = graph.rate if compact else None
        if N >= sk.COMPACT_NODES:  # (compact) g alone, initialised block by block as the search reaches it
            self.nd, self.pos, self.parent, self.fresh = sk.lazy_state(N, self.pdt)
            sk.init_blocks(sources, self.nd, self.pos, self.parent, self.pnone, self.fresh)
        else:
            self.nd = np.empty((N, 1 if compact else 2))
            self.nd[:, 0] = np.inf
            if not compact:
                self.nd[:, 1] = graph.rate
            self.parent = np.full(N, self.pnone, dtype=self.pdt)
            self.pos = np.full(N, sk._POS_NEW, dtype=np.int32)
        cap = min(N, sk.HEAP_START) + 8 * graph.edge_bits.shape[1] + len(sources)
        self.hk = np.empty(cap, dtype=np.float64)
        self.hv = np.empty(cap, dtype=np.int32)
        self.cnt = np.zeros(6, dtype=np.int64)
        self.settled = np.empty(ROUND, dtype=np.int64)
        self.n_settled = 0
        self.best = np.array([np.inf, -1.0, -1.0, -1.0])
        self.exact = exact
        # the kernel's bitmap of CLOSED nodes (None: it reads g), see search_kernel.use_closed_bitmap
        self.closed = np.zeros((N + 7) // 8, dtype=np.uint8) if sk.use_closed_bitmap(graph) else None
        self.touched = np.zeros((N >> TOUCH_SHIFT) + 1, dtype=np.uint8)
        self.touched[sources >> TOUCH_SHIFT] = 1
        self.seen = np.zeros_like(self.touched)
        self.reach = np.zeros_like(self.touched)
        self.offsets = reach_offsets(graph.dir_offset)
        _dilate(self.touched, self.seen, self.reach, self.offsets)
        sk._push_sources(sources, costs, None, 1.0, self.nd, self.parent, self.pnone, self.hk, self.hv, self.pos,
                         self.cnt, None)

    @property
    def g(self) -> np.ndarray:
        return self.nd[:, 0]

    @property
    def top(self) -> float:
        return float(self.hk[0]) if self.cnt[sk._HS] > 0 else math.inf

    def expand(self, count: int) -> None:
        """Settle up to ``count`` nodes (fewer when OPEN empties), recording them in ``settled``."""
        gr = self.graph
        self.n_settled = 0
        while self.n_settled < count and self.cnt[sk._HS] > 0:
            before = int(self.cnt[sk._EXP])
            code = sk._run(self.nd, self.rate, gr.edge_bits, gr.dir_offset, gr.dir_length, None, 1.0, None, None,
                           self.parent, self.pnone, self.hk, self.hv, self.pos, self.cnt, -1,
                           count - self.n_settled, None, True, None, None, None, None, self.exact,
                           self.settled[self.n_settled:], self.touched, self.closed, self.fresh)
            self.n_settled += int(self.cnt[sk._EXP]) - before
            if code == sk._HEAP_FULL:
                self.hk, self.hv = sk._grown(self.hk, self.hv, int(self.cnt[sk._HS]))
        _dilate(self.touched, self.seen, self.reach, self.offsets)  # before the barrier: the other half reads it

    def scan(self, other: _Half) -> None:
        """Lower ``best`` by the meetings of the nodes settled in the last round with the other half."""
        gr = self.graph
        _meet(self.settled, self.n_settled, self.nd, self.rate, gr.edge_bits, gr.dir_offset, gr.dir_length,
              self.exact, other.g, other.touched, other.reach, self.best)

    def chain(self, node: int) -> np.ndarray:
        """Nodes from this half's root (a source) to ``node``."""
        return sk._extract_path(self.parent, self.pnone, self.graph.dir_offset, node)

    def nbytes(self) -> int:
        """Bytes of this half's arrays (the lazily committed ones counted whole: see :meth:`committed`)."""
        return sum(a.nbytes for a in (self.nd, self.parent, self.pos, self.hk, self.hv, self.settled, self.touched,
                                      self.seen, self.reach, self.closed, self.fresh) if a is not None)

    def committed(self) -> float:
        """The fraction of the per-node state's blocks this half initialised (1.0 when initialised eagerly)."""
        return 1.0 if self.fresh is None else float(np.count_nonzero(self.fresh)) / self.fresh.shape[0]

    def release(self) -> None:
        """Drop the per-node state (the half is not used again)."""
        self.nd = self.pos = self.parent = self.fresh = self.closed = None

    def complete(self) -> None:
        """Initialise the blocks the search never reached, so that g, pos and parent hold the state everywhere."""
        if self.fresh is not None:
            sk.init_blocks(np.flatnonzero(self.fresh == 0) << sk.FRESH_SHIFT, self.nd, self.pos, self.parent,
                           self.pnone, self.fresh)


def search_bidirectional(
    graph: StrideGraph,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    start_cost: np.ndarray,
    goal_cost: np.ndarray,
    deadline: float | None = None,
    max_expansions: int | None = None,
    parallel: bool | None = None,
) -> SearchResult:
    """Cheapest path from a virtual source (joined to ``starts`` by ``start_cost``) to a virtual goal
    (joined to ``goals`` by ``goal_cost``): the result of
    ``search(graph, starts, goals, start_cost=..., goal_cost=...)`` (same cost; the same path where
    the optimum is unique).

    Args:
        graph: a stride graph with symmetric edges whose offsets determine the opposite directions
            (:func:`reverse_directions`).
        starts, goals: (k,) node indices; start_cost, goal_cost: (k,) connector costs (>= 0).
        deadline: absolute ``time.perf_counter()`` value, checked every round.
        max_expansions: cap on the expansions of both halves together (status "limit").
        parallel: run the halves on two threads (None: when this process may use two cores).

    Returns:
        :class:`SearchResult` with ``expanded`` / ``generated`` summed over both halves; ``g``,
        ``pos``, ``parent_dir`` are the forward half's (cost-to-come where the forward half reached);
        ``extra`` holds ``expanded_forward``, ``expanded_backward``, ``rounds`` and ``meeting`` (x, y).
    """
    t0 = time.perf_counter()
    rev = reverse_directions(graph.dir_offset)
    if rev is None:
        raise ValueError("bidirectional search needs offsets that determine the opposite directions")
    N = graph.n_nodes
    starts = np.ascontiguousarray(np.atleast_1d(np.asarray(starts, dtype=np.int64)))
    goals = np.ascontiguousarray(np.atleast_1d(np.asarray(goals, dtype=np.int64)))
    for what, nodes in (("start", starts), ("goal", goals)):
        if nodes.size == 0 or np.any(nodes < 0) or np.any(nodes >= N):
            raise ValueError(f"{what} nodes {nodes.tolist()} outside the graph of {N} nodes")
    sc = np.ascontiguousarray(np.broadcast_to(np.asarray(start_cost, dtype=np.float64), starts.shape))
    gc = np.ascontiguousarray(np.broadcast_to(np.asarray(goal_cost, dtype=np.float64), goals.shape))
    if parallel is None:
        parallel = cores() >= 2
    pool = shared_pool() if parallel else None
    if pool is None:
        fwd = _Half(graph, starts, sc, graph.exact)
        bwd = _Half(graph, goals, gc, thread_copy(graph.exact))
    else:  # the halves' arrays written side by side (at 2 deg 30-80 ms of a 0.5 s search: the search 1.03x)
        fut = pool.submit(_Half, graph, goals, gc, thread_copy(graph.exact))
        try:
            fwd = _Half(graph, starts, sc, graph.exact)
        finally:
            bwd = fut.result()

    # the halves meet twice per round (hundreds of rounds at 1 deg): handed off by spinning, not the pool's queue
    lockstep = Lockstep(pool) if pool is not None else None

    def both(f_fwd, f_bwd) -> None:
        if lockstep is None:
            f_fwd()
            f_bwd()
        else:
            lockstep.both(f_fwd, f_bwd)

    try:
        status = "unreachable"
        rounds = 0
        tops = (fwd.top, bwd.top)  # tops at the end of the last round, whose settled nodes are scanned next
        while True:
            both(lambda: fwd.scan(bwd), lambda: bwd.scan(fwd))
            mu = min(fwd.best[0], bwd.best[0])
            if tops[0] + tops[1] >= mu:
                status = "found" if mu < math.inf else "unreachable"
                break
            if deadline is not None and time.perf_counter() > deadline:
                status = "timeout"
                break
            step = ROUND
            if max_expansions is not None:
                left = int(max_expansions) - int(fwd.cnt[sk._EXP] + bwd.cnt[sk._EXP])
                if left <= 0:
                    status = "limit"
                    break
                step = max(1, min(step, left // 2))
            both(lambda n=step: fwd.expand(n), lambda n=step: bwd.expand(n))
            tops = (fwd.top, bwd.top)
            rounds += 1
    finally:
        if lockstep is not None:
            lockstep.close()

    path = np.empty(0, np.int64)
    cost = math.inf
    goal_node = -1
    meeting = (-1, -1)
    if status == "found":
        if fwd.best[0] <= bwd.best[0]:
            x, y, d = int(fwd.best[1]), int(fwd.best[2]), int(fwd.best[3])
        else:  # the backward half's meeting (its x is ours y); the edge's forward direction is the opposite
            y, x, d = int(bwd.best[1]), int(bwd.best[2]), int(bwd.best[3])
            d = -1 if d < 0 else int(rev[d])
        meeting = (x, y)
        front = fwd.chain(x)
        back = bwd.chain(y)[::-1]  # y .. goal node
        path = np.concatenate([front, back[1:] if x == y else back])
        dirs = np.empty(max(len(path) - 1, 0), dtype=np.int64)
        nf = len(front)
        dirs[:nf - 1] = fwd.parent[front[1:]]
        k = nf - 1
        if x != y:
            dirs[k] = d
            k += 1
        dirs[k:] = rev[bwd.parent[back[:-1]].astype(np.int64)]
        cost = float(_path_cost(path, dirs, float(fwd.g[front[0]]), graph.rate, graph.dir_length,
                                thread_copy(graph.exact)))
        goal_node = int(path[-1])
    exp_f, exp_b = int(fwd.cnt[sk._EXP]), int(bwd.cnt[sk._EXP])
    gen = int(fwd.cnt[sk._GEN] + bwd.cnt[sk._GEN])
    nbytes = fwd.nbytes() + bwd.nbytes()
    committed = (fwd.committed(), bwd.committed())
    bwd.release()  # its memory is returned before the forward half's unreached blocks are initialised
    fwd.complete()
    return SearchResult(
        status=status, cost=cost, path=path, expanded=exp_f + exp_b, generated=gen, reopened=0,
        search_time_s=time.perf_counter() - t0, search_bytes=nbytes,
        g=fwd.g, pos=fwd.pos, parent_dir=fwd.parent,
        extra={"expanded_forward": exp_f, "expanded_backward": exp_b, "rounds": rounds, "meeting": meeting,
               "parallel": bool(pool is not None), "committed_forward": committed[0],
               "committed_backward": committed[1]},
        goal_node=goal_node, dir_offset=graph.dir_offset,
    )


def warmup() -> None:
    """Compile (or load from numba's cache) the halves' kernels in both layouts (rates copied beside g;
    rates read from the graph, the state committed lazily), so that no plan pays JIT time."""
    gr = sk.tiny_grid_graph((3, 3, 3))
    limit = sk.COMPACT_NODES
    try:
        for compact_from in (limit, 0):
            sk.COMPACT_NODES = compact_from
            for parallel in (False, True):
                search_bidirectional(gr, [0], [gr.n_nodes - 1], start_cost=[0.0], goal_cost=[0.0], parallel=parallel)
    finally:
        sk.COMPACT_NODES = limit

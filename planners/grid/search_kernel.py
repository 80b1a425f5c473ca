"""The one compiled best-first search that serves ``dijkstra``, ``astar`` and ``modified_dijkstra``.

The graph is a *stride graph*: nodes are the cells of an n-D array in C order, and
node ``v`` has at most ``D`` neighbours ``v + dir_offset[d]``. Which of them exist is
one bit per (node, direction) in ``edge_bits`` ((N, ceil(D/8)) uint8); the kernel
reads the bits and computes neighbours from the offsets on the fly, so there is no
adjacency list. The cost of the edge v -> v + dir_offset[d] is the trapezoid

    0.5 * (rate[v] + rate[u]) * dir_length[d]

(node cost rates times the edge's length), or, when the graph carries an exact edge model
(``StrideGraph.exact``, :mod:`planners.grid.exact_edges`), the closed-form integral of the
static cost along the edge. The thesis's 2-D grid is the special case
rate = 1, dir_length = 1 (every step costs 1, diagonals included).

The search is the thesis's (sec. 2.2, steps 1-4): OPEN is a 4-ary heap, CLOSE the
nodes marked closed; the node with the smallest key is selected, its children's
costs are computed, a child already OPEN keeps the smaller cost (3a), a CLOSED child
that gets a cheaper cost is re-opened (3b), a new child is added (3c); the search
stops when the goal is selected or OPEN is empty. The key is g for Dijkstra and
g + weight * h for (weighted) A*. Ties are broken by node index (or by a given rank,
e.g. the numbering of the thesis's figure 2.3): the order is (key, index) everywhere,
so results are reproducible.

The per-node arrays are (g, rate) pairs (and h for A*), the parent's direction and the heap
position, which also tells the state (a slot >= 0 on OPEN, -1 new, -2 closed): 21 bytes per
node for Dijkstra; from ``COMPACT_NODES`` nodes on (the 1 deg lattice has 16 M) the rates are
read from the graph's own array instead of a copy beside g, 13 bytes per node (130 MB less at
1 deg; 17 % slower at 2 deg, forward, in one process interleaved with the copy). A neighbour's
rate is then a cache line of its own, so a relaxation first bounds its cost with that rate at 0
and reads the rate only when the bound beats g (exact: rates >= 0 and rounding is monotone; 5 %
faster at 1 deg, 11.2 s against 11.8 s, the same expansions and path). A node's parent is
stored as the direction d of the edge it was reached by (parent = node - dir_offset[d]): one
byte (two with more than 254 directions) instead of a 4-byte index. The heap of (key, node)
pairs starts small and doubles when full: OPEN is the search's frontier, a few percent of the
nodes (62 k entries at most on the 2.1 M-node thesis-lift lattice at 2 deg). The heap is
4-ary: its sift-down is half as deep and a node's children share a cache line; on the 2 deg
thesis-lift lattice it searched 10-25 % faster than the binary heap
(the two kernels run interleaved, best of 4, on a shared machine). Lazy deletion instead of the
decrease-key (a new entry per improvement, stale ones skipped when popped, no heap positions to
write) searched 45 % slower at 5 and 2 deg: the heap grew by the duplicates. The two sifts are
called, not inlined into the expansion loop (forward search at 3, 2 and
1.5 deg 18, 18 and 13 % faster called, interleaved in one process, the same results; the
march's sifts, in :mod:`planners.grid.fmm_kernel`, measured the other way: 29 % slower called). The
likely cause, seen in the compiled code of the certified check's margins: numba's inlining counts
references to the arrays the inlined code binds, and loops keep LLVM from pruning those counts.

With exact edge costs (the extended stencil) Dijkstra skips a closed neighbour by a bitmap of the
closed nodes without reading its g (see ``_run``'s ``closed`` and :func:`use_closed_bitmap`).

``dijkstra`` runs this kernel from both ends at once by default (:mod:`planners.grid.bidirectional`:
two searches of this kernel, ``settled`` and ``touched`` recording what each half did, and on lattices of
``COMPACT_NODES`` and more ``fresh``: each half's state committed only in the blocks it reaches).

The compiled function runs a bounded number of expansions and returns, so the Python
wrapper checks the deadline every ``chunk`` expansions, grows the heap when it is full, and
resumes; compile time is paid by :func:`warmup` (numba ``cache=True`` keeps it on disk).
"""

from __future__ import annotations

import mmap
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from planners.grid.exact_edges import cost_arrays, costs_from
from planners.grid.threads import row_pointer

# node states (SearchResult.state); in the kernel, pos[v] >= 0 is OPEN, _POS_NEW and _POS_CLOSED the others
_POS_NEW, _POS_CLOSED = -1, -2
NEW, OPEN, CLOSED = 0, 1, 2
# return codes of the compiled chunk
_FOUND, _EXHAUSTED, _CHUNK_DONE, _HEAP_FULL = 0, 1, 2, 3
# counters layout
_HS, _EXP, _GEN, _REOP, _TRN, _TROV = 0, 1, 2, 3, 4, 5

DEFAULT_CHUNK = 8192
ARITY = 4  # children per heap node: half the depth of a binary heap (measured faster, see the module docstring)
HEAP_START = 1 << 14  # initial heap capacity (entries); doubled when full
COMPACT_NODES = 1 << 22  # from this many nodes on, the rates are read from the graph instead of copied
TOUCH_SHIFT = 6  # nodes per block of the ``touched`` map of _run: 64
PREFETCH_CLOSED_NODES = 1 << 20  # with the closed bitmap, neighbours are prefetched from this many nodes on (_run)
FRESH_SHIFT = 10  # nodes per block of the ``fresh`` map of _run: 1024 (g 8 kB, pos 4 kB, parent 1 kB)


@intrinsic
def prefetch(typingctx, arr, idx):  # pragma: no cover - compiled
    """Ask the cache for ``arr[idx]`` (row ``idx`` of a 2-D array) before it is read (LLVM's ``llvm.prefetch``,
    read, high locality): a hint, no effect on any value."""
    sig = types.void(arr, types.intp)

    def codegen(context, builder, signature, args):
        ptr = row_pointer(context, builder, signature.args[0], args[0], args[1])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


def use_compact(graph: StrideGraph) -> bool:
    """Whether the search reads the rates from the graph instead of a copy beside g: on lattices of
    ``COMPACT_NODES`` and more (memory), and with exact edge costs, whose relaxations never read a
    neighbour's rate (8 bytes per node instead of 16: half the search's memory for g; the search time
    on the extended stencil at 2 deg was unchanged within this VM's noise)."""
    return graph.n_nodes >= COMPACT_NODES or graph.exact is not None


def use_closed_bitmap(graph: StrideGraph) -> bool:
    """Whether Dijkstra skips closed neighbours by a bitmap of the closed nodes (``_run``'s ``closed``): with
    exact edge costs (the extended stencil), whose relaxations read nothing of a neighbour but its g. On the
    thesis-lift lattice, the kernels run interleaved in one process, best of 4-9: extended at 3 deg 17 %
    faster; full (trapezoid, g and rate side by side) 12 % slower at 5 and 2 deg, where the bitmap's load
    and branch come on top of a line the neighbour's rate needs anyway. The neighbours' g and heap positions
    are prefetched with it all the same on lattices beyond the cache (``PREFETCH_CLOSED_NODES``, see
    ``_run``), closed ones included: the bitmap saves the loads and the branches on g, not the lines."""
    return graph.exact is not None


@dataclass
class StrideGraph:
    """A graph on the cells of an n-D array, neighbours by strides (see the module docstring).

    Attributes:
        rate: (N,) float64 node cost rates (>= 0).
        edge_bits: (N, ceil(D/8)) uint8; bit d of node v set when the edge v -> v + dir_offset[d] exists.
            The bits must be symmetric (v -> u exists iff u -> v exists) and never point outside the array.
        dir_offset: (D,) int64 index offset of each direction.
        dir_length: (D,) float64 length of each direction's edge (the factor of the trapezoid).
        exact: None (trapezoid edge costs) or the model of :func:`planners.grid.exact_edges.exact_edge_model`
            (exact closed-form edge costs; the nodes are then a lattice in C order).
    """

    rate: np.ndarray
    edge_bits: np.ndarray
    dir_offset: np.ndarray
    dir_length: np.ndarray
    exact: tuple | None = None

    def __post_init__(self) -> None:
        self.rate = np.ascontiguousarray(self.rate, dtype=np.float64)
        self.edge_bits = np.ascontiguousarray(self.edge_bits, dtype=np.uint8)
        self.dir_offset = np.ascontiguousarray(self.dir_offset, dtype=np.int64)
        self.dir_length = np.ascontiguousarray(self.dir_length, dtype=np.float64)
        if self.edge_bits.ndim != 2 or self.edge_bits.shape[0] != self.rate.shape[0]:
            raise ValueError("edge_bits must be (N, nbytes) with N = len(rate)")
        if self.edge_bits.shape[1] * 8 < len(self.dir_offset):
            raise ValueError("edge_bits has fewer bits per node than there are directions")
        if self.dir_length.shape != self.dir_offset.shape:
            raise ValueError("dir_offset and dir_length must have the same length")

    @property
    def n_nodes(self) -> int:
        return int(self.rate.shape[0])

    def edge_count(self) -> int:
        """Number of directed edges (set bits)."""
        return int(np.unpackbits(self.edge_bits, bitorder="little").sum())

    def nbytes(self) -> int:
        return int(self.rate.nbytes + self.edge_bits.nbytes)


@dataclass
class SearchResult:
    """Outcome of :func:`search`.

    Attributes:
        status: "found", "unreachable" (OPEN emptied before the goal), "timeout" (deadline)
            or "limit" (expansion cap); "complete" for an exhaustive search (goal < 0).
        cost: g of the goal (inf unless found).
        path: node indices start..goal (empty unless found).
        expanded: nodes selected from OPEN (re-expansions counted again).
        generated: children produced (edges relaxed, allowed neighbours only).
        reopened: CLOSED nodes put back on OPEN with a cheaper cost (thesis step 3b).
        search_time_s: wall seconds inside the search.
        search_bytes: bytes of the search's own arrays (per-node arrays and the heap's final capacity).
        g: (N,) cost-to-come (inf where never reached); state: (N,) 0 new, 1 open, 2 closed (computed from
            ``pos`` when read: pos >= 0 open, -1 new, -2 closed);
        parent_dir: (N,) uint8 or uint16: the direction d of the edge each node was reached by
            (its parent is node - dir_offset[d]); the dtype's largest value for none.
        parent: (N,) int32 parent node (-1 none), computed from ``parent_dir`` when read.
        trace: for tiny graphs, one dict per expansion (see :func:`search`).
        goal_node: the goal node reached (with several goal nodes, the one chosen), -1 unless found.
    """

    status: str
    cost: float
    path: np.ndarray
    expanded: int
    generated: int
    reopened: int
    search_time_s: float
    search_bytes: int
    g: np.ndarray
    pos: np.ndarray
    parent_dir: np.ndarray
    trace: list[dict[str, Any]] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    goal_node: int = -1
    dir_offset: np.ndarray | None = field(default=None, repr=False)

    @property
    def found(self) -> bool:
        return self.status == "found"

    @property
    def state(self) -> np.ndarray:
        """(N,) uint8 node states: 0 new, 1 open, 2 closed (from ``pos``)."""
        return _states_into(self.pos, np.empty(self.pos.shape[0], np.uint8))

    @property
    def parent(self) -> np.ndarray:
        """(N,) int32 parent node of every node (-1 none), from ``parent_dir``."""
        pnone = int(np.iinfo(self.parent_dir.dtype).max)
        return _parent_nodes(self.parent_dir, pnone, self.dir_offset)


# ----------------------------------------------------------------------------- compiled parts


@njit(cache=True, inline="always")
def trapezoid(ra, rb, length):
    """The trapezoid cost of an edge of ``length`` between nodes of rates ra, rb (the one formula:
    the kernel and :mod:`planners.grid.bidirectional` call it, so their sums agree bit for bit)."""
    return 0.5 * (ra + rb) * length


@njit(cache=True, inline="always")
def _less(ka, va, kb, vb, rank):
    """(key, index) order, or (key, rank) when a rank array is given."""
    if ka < kb:
        return True
    if ka > kb:
        return False
    if rank is None:
        return va < vb
    else:
        return rank[va] < rank[vb]


@njit(cache=True)
def _sift_up(hk, hv, pos, rank, i, k, v):
    """Move the hole at i up until (k, v) fits, then place it there."""
    _rise(hk, hv, pos, rank, i, 0, k, v)


@njit(cache=True, inline="always")
def _rise(hk, hv, pos, rank, i, top, k, v):
    """:func:`_sift_up` that stops at slot ``top`` (the bottom-up sift-down's second half)."""
    while i > top:
        p = (i - 1) // ARITY
        if _less(k, v, hk[p], hv[p], rank):
            hk[i] = hk[p]
            hv[i] = hv[p]
            pos[hv[i]] = i
            i = p
        else:
            break
    hk[i] = k
    hv[i] = v
    pos[v] = i


@njit(cache=True)
def _sift_down(hk, hv, pos, rank, i, size, k, v):
    """Move the hole at i down until (k, v) fits, then place it there.

    Bottom-up: the hole first goes down the path of smallest children to a leaf (the children compared
    with each other only), then (k, v) rises from there, no higher than i. The entry placed after a pop is
    the heap's last, which belongs near the bottom, so this skips most comparisons with it and their
    unpredictable branches: the search 1.02-1.05x at 2 deg (both ends, forward) and 1 deg, the two sifts
    alternating in one process, 3-8 rounds. The same pops: (key, index) is a strict total order (so is
    (key, rank) with distinct ranks), so which entry is the smallest never depends on the arrangement."""
    i0 = i
    while True:
        c = ARITY * i + 1
        if c >= size:
            break
        bk = hk[c]
        bv = hv[c]
        e = min(c + ARITY, size)
        for cc in range(c + 1, e):
            if _less(hk[cc], hv[cc], bk, bv, rank):
                c = cc
                bk = hk[cc]
                bv = hv[cc]
        hk[i] = bk
        hv[i] = bv
        pos[bv] = i
        i = c
    _rise(hk, hv, pos, rank, i, i0, k, v)


@njit(cache=True)
def _init_block(b, nd, pos, parent, pnone):
    """Initialise block b of the lazily committed state (see ``_run``'s ``fresh``): g inf, new, no parent."""
    lo = b << FRESH_SHIFT
    hi = min(lo + (1 << FRESH_SHIFT), pos.shape[0])
    for v in range(lo, hi):
        nd[v, 0] = np.inf
        pos[v] = _POS_NEW
        parent[v] = pnone


def init_blocks(nodes: np.ndarray, nd: np.ndarray, pos: np.ndarray, parent: np.ndarray, pnone: int,
                fresh: np.ndarray) -> None:
    """Initialise the blocks of ``nodes`` not yet initialised (see ``_run``'s ``fresh``), e.g. the sources'."""
    for b in np.unique(np.asarray(nodes, dtype=np.int64) >> FRESH_SHIFT):
        if fresh[b] == 0:
            _init_block(int(b), nd, pos, parent, pnone)
            fresh[b] = 1


def lazy_state(n_nodes: int, pdt: type) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The compact per-node state of a search, (nd (N, 1) float64, pos (N,) int32, parent (N,) pdt,
    fresh (ceil(N / 2**FRESH_SHIFT),) uint8 zeros), in anonymous memory that the system commits page by
    page when first written: nothing is initialised, ``_run`` initialises a block when it first reaches
    it (``fresh``). numpy's own large arrays are advised huge pages (2 MB), which a search reaching half
    of the blocks commits almost entirely (75 % of the 2 MB pages against 47 % of the 4 kB blocks on the
    1 deg thesis-lift lattice, each half of the bidirectional search); this memory is not."""
    def raw(count: int, dtype: type) -> np.ndarray:
        dt = np.dtype(dtype)
        return np.frombuffer(mmap.mmap(-1, max(count * dt.itemsize, 1)), dtype=dt, count=count)

    nd = raw(n_nodes, np.float64).reshape(n_nodes, 1)
    fresh = np.zeros((n_nodes >> FRESH_SHIFT) + 1, dtype=np.uint8)
    return nd, raw(n_nodes, np.int32), raw(n_nodes, pdt), fresh


@njit(cache=True)
def _push_start(start, start_cost, h, weight, nd, parent, pnone, hk, hv, pos, cnt):
    nd[start, 0] = start_cost
    k = start_cost
    if h is not None:
        k = start_cost + weight * nd[start, nd.shape[1] - 1]
    parent[start] = pnone
    hk[0] = k
    hv[0] = start
    pos[start] = 0
    cnt[_HS] = 1


@njit(cache=True)
def _push_sources(starts, costs, h, weight, nd, parent, pnone, hk, hv, pos, cnt, rank):
    """Put several start nodes on OPEN with their own initial costs (a virtual source joined to each)."""
    for i in range(starts.shape[0]):
        v = starts[i]
        c = costs[i]
        if h is not None:
            if nd[v, nd.shape[1] - 1] == np.inf:
                continue
        if not (c < nd[v, 0]):
            continue
        nd[v, 0] = c
        k = c
        if h is not None:
            k = c + weight * nd[v, nd.shape[1] - 1]
        parent[v] = pnone
        if pos[v] >= 0:
            _sift_up(hk, hv, pos, rank, pos[v], k, v)
        else:
            hs = cnt[_HS]
            cnt[_HS] = hs + 1
            _sift_up(hk, hv, pos, rank, hs, k, v)


@njit(cache=True, nogil=True)
def _run(nd, rate, bits, dir_off, dir_len, h, weight, allowed, rank,
         parent, pnone, hk, hv, pos, cnt, goal, max_exp, trace, reopen, goal_mask=None, goal_nodes=None,
         goal_costs=None, best=None, exact=None, settled=None, touched=None, closed=None, fresh=None):
    """Expand up to max_exp nodes. Returns 0 goal selected, 1 OPEN empty, 2 chunk done, 3 heap full.

    The heap (hk, hv) may be shorter than N: before each expansion the kernel returns 3 unless
    there is room for all of the node's children, and the caller grows it and calls again.

    ``goal_mask`` (N,) uint8 (1 at goal nodes), ``goal_nodes`` (k,), ``goal_costs`` (k,) and ``best``
    [cost, node] (2,) give a virtual goal joined to every goal node v by an edge of cost
    goal_costs[j] (goal_nodes[j] = v; a node listed twice offers its smaller cost): selecting a
    goal node offers g + that cost as the virtual goal's cost, and the search ends ("goal
    selected") once that offer is no more than the smallest key on OPEN, as if the virtual goal
    had been selected. (A byte mask, not an (N,) cost array: np.zeros leaves its pages
    unallocated but where goals are, 131 MB less on the 1 deg lattice.)

    ``nd[v] = (g[v], rate[v])``, or ``(g[v], rate[v], h[v])`` with a heuristic (``h`` is then
    the caller's array, used as a flag), side by side, so a relaxation touches one cache line
    per neighbour; with ``rate`` given (the graph's array, for lattices of ``COMPACT_NODES`` and
    more) the rates are not copied and ``nd[v] = (g[v][, h[v]])``. The heap holds (key, node)
    pairs inline (hk, hv) with pos[node] its slot, so comparisons read contiguous memory; key =
    g, or g + weight * h with a heuristic.
    ``reopen``: put a CLOSED node back on OPEN when a cheaper cost arrives (thesis step 3b);
    when False, CLOSED nodes are final (weighted A* without re-expansions).
    ``exact``: None, or an exact edge model (cost of v -> u in closed form, see StrideGraph).
    ``trace`` is None or the tuple
    (sel, nchild, child, child_g, snap_state, snap_g, snap_parent, snap_close, closeseq).
    ``settled``: None, or a (max_exp,) int64 array that receives the nodes selected by this call, in
    order (:mod:`planners.grid.bidirectional` scans them for meetings); ``done`` of them are written,
    which is ``cnt[_EXP]`` after the call minus before. ``touched``: None, or a uint8 array in which
    a node u put on OPEN sets ``touched[u >> TOUCH_SHIFT]`` (the blocks of nodes this search reached).
    ``closed``: None, or a bitmap ((N + 7) // 8,) uint8 of the CLOSED nodes (bit u & 7 of byte u >> 3),
    for Dijkstra only (no ``h``): a closed neighbour is then skipped from the bitmap without reading its
    g. That skips only relaxations that fail anyway: with edge costs >= 0 the keys leave OPEN in
    nondecreasing order, so a node closed before v has g[u] <= g[v] <= g[v] + cost, in floats too
    (x + c >= x for c >= 0), and Dijkstra never re-opens. The bitmap is 1/64 of g's bytes and stays
    in cache where g does not (the 1 deg lattice's g is 131 MB, its bitmap 2 MB).
    ``fresh``: None, or a uint8 map of blocks of ``2**FRESH_SHIFT`` nodes whose (g, pos, parent) are
    initialised (1) or not yet (0: the memory was never written, see :func:`lazy_state`): a
    neighbour in a block not yet initialised has its block initialised (g inf, new, no parent) before
    it is read, so a search writes, and the system commits, only the pages of the blocks it reaches.
    Compact layout only (``rate`` given: ``nd`` holds g alone).
    """
    nbytes = bits.shape[1]
    hcol = nd.shape[1] - 1  # h is the last column when there is one
    hs = cnt[_HS]
    expanded = cnt[_EXP]
    generated = cnt[_GEN]
    reopened = cnt[_REOP]
    done = 0
    code = _EXHAUSTED
    cap = hk.shape[0] - bits.shape[1] * 8  # room for every child of the next node
    if exact is not None:  # the model's arrays taken out of its tuple once (see exact_edges.cost_arrays)
        xs0, xs1, xs2, xs3, xs4, xs5, xs6, xs7, xs8, xs9, xs10, xs11, xs12, xs13 = cost_arrays(exact)
    while hs > 0:
        if done >= max_exp:
            code = _CHUNK_DONE
            break
        if goal_mask is not None:
            if best[0] <= hk[0]:
                code = _FOUND
                break
        if hs > cap:
            code = _HEAP_FULL
            break
        v = hv[0]
        hs -= 1
        if hs > 0:
            _sift_down(hk, hv, pos, rank, 0, hs, hk[hs], hv[hs])
            if trace is None:
                # the new top is probably the next node to expand: its rows asked for now arrive while this
                # node is expanded (a popped node's rows were last touched when it was pushed, long evicted;
                # with the neighbours' pos rows below, 2 deg thesis-lift forward search 1.43x, from both
                # ends on two threads 1.11x, geometric means of 5 interleaved process pairs; 1 deg plan 1.15x)
                nxt = hv[0]
                prefetch(nd, nxt)
                prefetch(bits, nxt)
                prefetch(pos, nxt)
                if rate is not None:
                    prefetch(rate, nxt)
                if goal_mask is not None:
                    prefetch(goal_mask, nxt)
        pos[v] = _POS_CLOSED
        if closed is not None:
            closed[v >> 3] |= np.uint8(1 << (v & 7))
        if settled is not None:
            settled[done] = v
        expanded += 1
        done += 1
        t = -1
        if trace is not None:
            t = cnt[_TRN]
            if t < trace[0].shape[0]:
                trace[0][t] = v
                trace[1][t] = 0
                trace[8][v] = expanded
                cnt[_TRN] = t + 1
            else:
                cnt[_TROV] = 1
                t = -1
        if v == goal:
            if trace is not None:
                if t >= 0:
                    _snapshot(trace, t, pos, nd, parent, pnone, dir_off)
            code = _FOUND
            break
        if goal_mask is not None:
            if goal_mask[v] != 0:
                for j in range(goal_nodes.shape[0]):
                    if goal_nodes[j] == v:
                        if nd[v, 0] + goal_costs[j] < best[0]:
                            best[0] = nd[v, 0] + goal_costs[j]
                            best[1] = v
        gv = nd[v, 0]
        if rate is None:
            rv = nd[v, 1]
        else:
            rv = rate[v]
        if trace is None and (closed is None or nd.shape[0] >= PREFETCH_CLOSED_NODES):
            # every neighbour's g asked for before the first is read, so that their cache misses overlap
            # (full stencil: search 0.89x at 2 deg on thesis-lift in the geometric mean of 9 process pairs,
            # A* on heavy-lift 0.83x, the whole 1 deg plan 0.82x in 3 pairs). A block of the lazily committed
            # state not yet written is no fault: a prefetch is a hint. pos is read when the relaxation
            # succeeds; the graph's rates (compact layout) after the bound passes: asked for too (the rates:
            # 1 deg plan 1.1x, 4 of 5 interleaved pairs). With the closed bitmap (extended stencil) every
            # neighbour is asked for too, before its 98 costs are computed, which covers the misses, on
            # lattices of PREFETCH_CLOSED_NODES and more: the search at 2 deg (2.1 M nodes) 1.21x (thesis-lift,
            # both ends), 1.15x (shelf, heavy-lift), 1.34x (forward); at 3 deg (0.6 M nodes, its state in
            # cache) 0.96x; the old and this kernel alternating in one process, 4-10 rounds. Prefetching
            # only the neighbours the bitmap leaves open was 0.96x of this at 2 deg (its branches).
            for byte in range(nbytes):
                b8 = bits[v, byte]
                d = byte * 8
                while b8 != 0:
                    if b8 & 1:
                        prefetch(nd, v + dir_off[d])
                        prefetch(pos, v + dir_off[d])
                        if rate is not None and exact is None:
                            prefetch(rate, v + dir_off[d])
                    b8 >>= 1
                    d += 1
        ecost = dir_len  # (unused without an exact model; typed like the cost buffer)
        if exact is not None:
            ecost = costs_from(v, xs0, xs1, xs2, xs3, xs4, xs5, xs6, xs7, xs8, xs9, xs10, xs11, xs12, xs13)
        for byte in range(nbytes):
            b8 = bits[v, byte]
            d = byte * 8
            while b8 != 0:
                if b8 & 1:
                    u = v + dir_off[d]
                    ok = True
                    if allowed is not None:
                        if allowed[u] == 0:
                            ok = False
                    if ok:
                        generated += 1
                        if fresh is not None:
                            if fresh[u >> FRESH_SHIFT] == 0:
                                _init_block(u >> FRESH_SHIFT, nd, pos, parent, pnone)
                                fresh[u >> FRESH_SHIFT] = 1
                        if closed is not None and h is None:
                            if closed[u >> 3] & np.uint8(1 << (u & 7)):
                                ok = False  # closed: g[u] <= g[v] (see the docstring), the relaxation fails
                    if ok and rate is not None and exact is None and trace is None:
                        # rate[u] is a cache line of its own here (g is another): first the cost with
                        # rate[u] = 0, a lower bound of ng in floats too (rates >= 0, rounding monotone)
                        if gv + trapezoid(rv, 0.0, dir_len[d]) >= nd[u, 0]:
                            ok = False  # ng >= g[u]: the relaxation fails without reading rate[u]
                    if ok:
                        if exact is None:
                            if rate is None:
                                ru = nd[u, 1]
                            else:
                                ru = rate[u]
                            ng = gv + trapezoid(rv, ru, dir_len[d])
                        else:
                            ng = gv + ecost[d]
                        if trace is not None:
                            if t >= 0:
                                kk = trace[1][t]
                                trace[2][t, kk] = u
                                trace[3][t, kk] = ng
                                trace[1][t] = kk + 1
                        if ng < nd[u, 0] and (reopen or pos[u] != _POS_CLOSED):
                            ku = ng
                            push = True
                            if h is not None:
                                hu = nd[u, hcol]
                                if hu == np.inf:
                                    push = False  # the relaxation proves u cannot reach the goal
                                ku = ng + weight * hu
                            if push:
                                nd[u, 0] = ng
                                parent[u] = d
                                pu = pos[u]
                                if pu >= 0:
                                    _sift_up(hk, hv, pos, rank, pu, ku, u)
                                else:
                                    if pu == _POS_CLOSED:
                                        reopened += 1
                                    if touched is not None:
                                        touched[u >> TOUCH_SHIFT] = 1
                                    hs += 1
                                    _sift_up(hk, hv, pos, rank, hs - 1, ku, u)
                b8 >>= 1
                d += 1
        if trace is not None:
            if t >= 0:
                _snapshot(trace, t, pos, nd, parent, pnone, dir_off)
    if code == _EXHAUSTED and goal_mask is not None:
        if best[0] < np.inf:
            code = _FOUND
    cnt[_HS] = hs
    cnt[_EXP] = expanded
    cnt[_GEN] = generated
    cnt[_REOP] = reopened
    return code


@njit(cache=True)
def _snapshot(trace, t, pos, nd, parent, pnone, dir_off):
    _states_into(pos, trace[4][t])
    trace[5][t, :] = nd[:, 0]
    for v in range(parent.shape[0]):
        trace[6][t, v] = -1 if parent[v] == pnone else v - dir_off[parent[v]]
    trace[7][t, :] = trace[8]


@njit(cache=True)
def _extract_path(parent, pnone, dir_off, goal):
    """Nodes from the root of goal's parent chain (a node without a parent) to goal."""
    n = 1
    v = goal
    while parent[v] != pnone:
        v -= dir_off[parent[v]]
        n += 1
    out = np.empty(n, dtype=np.int64)
    v = goal
    for i in range(n - 1, -1, -1):
        out[i] = v
        if i > 0:
            v -= dir_off[parent[v]]
    return out


@njit(cache=True)
def _states_into(pos, out):
    for v in range(pos.shape[0]):
        p = pos[v]
        out[v] = OPEN if p >= 0 else (CLOSED if p == _POS_CLOSED else NEW)
    return out


@njit(cache=True)
def _parent_nodes(parent, pnone, dir_off):
    out = np.empty(parent.shape[0], np.int32)
    for v in range(parent.shape[0]):
        out[v] = -1 if parent[v] == pnone else v - dir_off[parent[v]]
    return out


# ----------------------------------------------------------------------------- Python entry


def search(
    graph: StrideGraph,
    start: int,
    goal: int,
    *,
    start_cost: float = 0.0,
    heuristic: np.ndarray | None = None,
    weight: float = 1.0,
    allowed: np.ndarray | None = None,
    rank: np.ndarray | None = None,
    deadline: float | None = None,
    max_expansions: int | None = None,
    trace: bool = False,
    chunk: int = DEFAULT_CHUNK,
    reopen: bool = True,
    goal_cost: np.ndarray | None = None,
) -> SearchResult:
    """Best-first search from ``start`` to ``goal`` on a stride graph.

    Args:
        graph: the graph (see :class:`StrideGraph`).
        start, goal: node indices; ``goal < 0`` searches until OPEN is empty (all
            cost-to-come values, e.g. for a heuristic table). ``start`` may also be a sequence
            of nodes (a virtual source joined to each; see ``start_cost``), and with
            ``goal_cost`` ``goal`` is a sequence of goal nodes.
        start_cost: g of the start node (the cost of a connector leading to it); with several
            start nodes, one cost each.
        goal_cost: with several goal nodes, the cost of the connector from each to a virtual
            goal; the search then minimises g(v) + goal_cost(v) over the goal nodes v (exactly:
            it stops once that sum is no more than every key on OPEN), and
            ``SearchResult.goal_node`` tells which one it reached. ``cost`` stays g of that node.
        heuristic: (N,) float64 h >= 0 (inf: cannot reach the goal, never opened), or None (Dijkstra).
        weight: key = g + weight * h (weighted A* when > 1).
        allowed: (N,) uint8/bool mask of nodes the search may enter (a corridor), or None.
        rank: (N,) int64 tie-break rank replacing the node index, or None.
        deadline: absolute ``time.perf_counter()`` value; checked every ``chunk`` expansions.
        max_expansions: cap on expansions (status "limit").
        trace: record, after every expansion, the selected node, its children with their
            cost through it, and the OPEN / CLOSE lists (only for graphs of <= 4096 nodes).
        chunk: expansions between deadline checks.
        reopen: re-open CLOSED nodes reached more cheaply (the thesis's rule; needed for
            optimality under an inconsistent heuristic). False makes CLOSED final, which keeps
            weighted A*'s cost within weight x optimum for a consistent heuristic (Likhachev,
            Gordon and Thrun, ARA*, NIPS 2003) and avoids its re-expansions.

    Returns:
        :class:`SearchResult`.
    """
    t0 = time.perf_counter()
    N = graph.n_nodes
    multi_start = np.ndim(start) > 0
    starts = np.atleast_1d(np.asarray(start, dtype=np.int64))
    start_costs = np.ascontiguousarray(np.broadcast_to(np.asarray(start_cost, dtype=np.float64), starts.shape))
    virtual_goal = goal_cost is not None
    gmask = goals = costs = best = None
    if virtual_goal:
        goals = np.ascontiguousarray(np.atleast_1d(np.asarray(goal, dtype=np.int64)))
        costs = np.ascontiguousarray(np.broadcast_to(np.asarray(goal_cost, dtype=np.float64), goals.shape))
        if goals.size == 0 or np.any(goals < 0) or np.any(goals >= N):
            raise ValueError(f"goal nodes {goals.tolist()} outside the graph of {N} nodes")
        gmask = np.zeros(N, dtype=np.uint8)
        gmask[goals] = 1
        best = np.array([np.inf, -1.0])
        if trace:
            raise ValueError("trace is not available with several goal nodes")
        goal = -1
    elif goal >= N:
        raise ValueError(f"goal {goal} outside the graph of {N} nodes")
    if starts.size == 0 or np.any(starts < 0) or np.any(starts >= N):
        raise ValueError(f"start {start} outside the graph of {N} nodes")
    compact = use_compact(graph)
    nd = np.empty((N, (1 if compact else 2) + (heuristic is not None)))
    nd[:, 0] = np.inf
    rate = graph.rate if compact else None
    if not compact:
        nd[:, 1] = graph.rate
    g = nd[:, 0]
    pdt = np.uint8 if len(graph.dir_offset) < 255 else np.uint16
    pnone = int(np.iinfo(pdt).max)
    parent = np.full(N, pnone, dtype=pdt)
    hcap = min(N, HEAP_START) + 8 * graph.edge_bits.shape[1]
    hk = np.empty(hcap, dtype=np.float64)
    hv = np.empty(hcap, dtype=np.int32)
    pos = np.full(N, -1, dtype=np.int32)
    cnt = np.zeros(6, dtype=np.int64)
    h = None
    if heuristic is not None:
        h = np.ascontiguousarray(heuristic, dtype=np.float64)
        if h.shape != (N,):
            raise ValueError(f"heuristic must have shape ({N},), got {h.shape}")
        if np.any(h < 0) or np.any(np.isnan(h)):
            raise ValueError("heuristic values must be >= 0 (inf allowed)")
        nd[:, -1] = h
    al = None
    if allowed is not None:
        al = np.ascontiguousarray(allowed, dtype=np.uint8)
        if al.shape != (N,):
            raise ValueError(f"allowed must have shape ({N},), got {al.shape}")
    rk = None
    if rank is not None:
        rk = np.ascontiguousarray(rank, dtype=np.int64)
        if rk.shape != (N,):
            raise ValueError(f"rank must have shape ({N},), got {rk.shape}")
    tr = None
    if trace:
        if N > 4096:
            raise ValueError("trace is for tiny graphs (<= 4096 nodes)")
        cap = 4 * N + 4
        D = len(graph.dir_offset)
        tr = (np.full(cap, -1, np.int64), np.zeros(cap, np.int64), np.full((cap, D), -1, np.int64),
              np.zeros((cap, D)), np.zeros((cap, N), np.uint8), np.zeros((cap, N)),
              np.zeros((cap, N), np.int32), np.zeros((cap, N), np.int64), np.zeros(N, np.int64))
    # Dijkstra without a trace (which records every child, closed ones too) skips closed children by a bitmap
    closed = np.zeros((N + 7) // 8, np.uint8) if use_closed_bitmap(graph) and h is None and tr is None else None
    fixed_bytes = (sum(a.nbytes for a in (nd, parent, pos)) + (0 if al is None else al.nbytes)
                   + (0 if gmask is None else gmask.nbytes) + (0 if closed is None else closed.nbytes))
    w = float(weight)
    if not (w >= 0):
        raise ValueError(f"weight must be >= 0, got {weight}")

    status = "complete" if goal < 0 and not virtual_goal else "unreachable"
    if multi_start:
        _push_sources(starts, start_costs, h, w, nd, parent, pnone, hk, hv, pos, cnt, rk)
    elif h is not None and h[int(starts[0])] == np.inf:
        pass  # start provably cannot reach the goal: OPEN stays empty
    else:
        _push_start(int(starts[0]), float(start_costs[0]), h, w, nd, parent, pnone, hk, hv, pos, cnt)
    chunk = max(int(chunk), 1)
    while True:
        step = chunk
        if max_expansions is not None:
            left = int(max_expansions) - int(cnt[_EXP])
            if left <= 0:
                status = "limit"
                break
            step = min(step, left)
        code = _run(nd, rate, graph.edge_bits, graph.dir_offset, graph.dir_length, h, w, al, rk,
                    parent, pnone, hk, hv, pos, cnt, int(goal), step, tr, bool(reopen), gmask, goals, costs, best,
                    graph.exact, None, None, closed)
        if code == _FOUND:
            status = "found"
            break
        if code == _EXHAUSTED:
            break
        if code == _HEAP_FULL:
            hk, hv = _grown(hk, hv, int(cnt[_HS]))
            continue
        if deadline is not None and time.perf_counter() > deadline:
            status = "timeout"
            break
    search_bytes = fixed_bytes + hk.nbytes + hv.nbytes
    goal_node = int(best[1]) if virtual_goal and status == "found" else int(goal)
    path = _extract_path(parent, pnone, graph.dir_offset, goal_node) if status == "found" else np.empty(0, np.int64)
    cost = float(g[goal_node]) if status == "found" else float("inf")
    steps = _trace_steps(tr, cnt, h, w, rk) if tr is not None else None
    return SearchResult(
        status=status, cost=cost, path=path, expanded=int(cnt[_EXP]), generated=int(cnt[_GEN]),
        reopened=int(cnt[_REOP]), search_time_s=time.perf_counter() - t0, search_bytes=int(search_bytes),
        g=g, pos=pos, parent_dir=parent, trace=steps,
        extra={"trace_overflow": bool(cnt[_TROV])} if tr is not None else {},
        goal_node=goal_node if status == "found" else -1, dir_offset=graph.dir_offset,
    )


def _grown(hk: np.ndarray, hv: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The heap arrays with twice the capacity, the first ``size`` entries kept."""
    k2 = np.empty(2 * hk.shape[0], dtype=hk.dtype)
    v2 = np.empty(2 * hv.shape[0], dtype=hv.dtype)
    k2[:size] = hk[:size]
    v2[:size] = hv[:size]
    return k2, v2


def _trace_steps(tr: tuple, cnt: np.ndarray, h: np.ndarray | None, weight: float,
                 rank: np.ndarray | None) -> list[dict[str, Any]]:
    """Turn the recorded snapshots into one dict per expansion.

    Each step: ``select`` (node, parent, g), ``children`` [(node, via, cost through it)] in
    rank order, ``open`` [(node, parent, g)] sorted by (key, rank), ``close`` [(node, parent, g)]
    in the order the nodes were closed. Lists use node indices (or ranks when given).
    """
    sel, nchild, child, child_g, s_state, s_g, s_parent, s_close, _ = tr
    N = s_state.shape[1]
    rk = np.arange(N) if rank is None else rank
    steps = []
    for t in range(int(cnt[_TRN])):
        v = int(sel[t])
        st, gg, par, cl = s_state[t], s_g[t], s_parent[t], s_close[t]

        def lab(x: int) -> int | None:
            return None if x < 0 else int(rk[x])

        kids = [(int(child[t, k]), float(child_g[t, k])) for k in range(int(nchild[t]))]
        kids.sort(key=lambda c: rk[c[0]])
        # select entry: the node's (parent, g) at the time of selection = after-step values for v
        step = {"select": (lab(v), lab(int(par[v])), float(gg[v])),
                "children": [(lab(u), lab(v), c) for u, c in kids]}
        opened = np.flatnonzero(st == OPEN)
        # OPEN in the kernel's order: (key, rank), key = g (+ weight * h)
        okey = [(float(gg[u]) + (0.0 if h is None else weight * float(h[u])), int(rk[u]), int(u))
                for u in opened]
        okey.sort()
        step["open"] = [(lab(u), lab(int(par[u])), float(gg[u])) for _, _, u in okey]
        closed = np.flatnonzero(st == CLOSED)
        closed = closed[np.argsort(cl[closed], kind="stable")]
        step["close"] = [(lab(int(u)), lab(int(par[u])), float(gg[u])) for u in closed]
        steps.append(step)
    return steps


# ----------------------------------------------------------------------------- warm-up


def tiny_grid_graph(shape: tuple[int, ...] = (4, 4)) -> StrideGraph:
    """A small fully-connected stride graph (3^n - 1 neighbours, unit rates), for warm-up and tests."""
    shape = tuple(int(s) for s in shape)
    n = len(shape)
    steps = np.array([s for s in np.ndindex(*(3,) * n)], dtype=np.int64) - 1
    steps = steps[np.any(steps != 0, axis=1)]
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(n)], dtype=np.int64)
    N = int(np.prod(shape))
    coords = np.array(np.unravel_index(np.arange(N), shape)).T
    D = len(steps)
    bits = np.zeros((N, (D + 7) // 8), np.uint8)
    for d, s in enumerate(steps):
        c = coords + s
        ok = np.all((c >= 0) & (c < np.array(shape)), axis=1)
        bits[ok, d >> 3] |= np.uint8(1 << (d & 7))
    return StrideGraph(np.ones(N), bits, steps @ strides, np.linalg.norm(steps, axis=1).astype(float))


def warmup() -> float:
    """Compile (or load from numba's on-disk cache) every variant the planners use; returns seconds.

    Call once before timing planners, so that JIT compilation is not counted as planning time.
    """
    global COMPACT_NODES
    t0 = time.perf_counter()
    gr = tiny_grid_graph((3, 3, 3))
    N = gr.n_nodes
    h = np.zeros(N)
    allowed = np.ones(N, np.uint8)
    limit = COMPACT_NODES
    try:
        for compact_from in (limit, 0):  # both layouts: rates copied and rates read from the graph
            COMPACT_NODES = compact_from
            search(gr, 0, N - 1)
            search(gr, 0, N - 1, heuristic=h)
            search(gr, 0, N - 1, heuristic=h, weight=2.0, reopen=False)
            search(gr, 0, N - 1, allowed=allowed)
            search(gr, 0, N - 1, heuristic=h, allowed=allowed)
            search(gr, 0, -1)
            search(gr, [0, 1], [N - 1, N - 2], start_cost=[0.0, 0.5], goal_cost=[0.0, 0.1])
            search(gr, [0, 1], [N - 1, N - 2], start_cost=[0.0, 0.5], goal_cost=[0.0, 0.1], heuristic=h)
            search(gr, [0, 1], -1, start_cost=[0.0, 0.5])
    finally:
        COMPACT_NODES = limit
    g2 = tiny_grid_graph((3, 3))
    search(g2, 0, 8, trace=True, rank=np.arange(9))
    search(g2, 0, 8, trace=True)
    return time.perf_counter() - t0

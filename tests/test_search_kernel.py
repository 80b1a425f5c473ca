"""The compiled search kernel against scipy's Dijkstra on random stride graphs, and its contract."""

from __future__ import annotations

import gc
import time
import tracemalloc

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from planners.grid import search_kernel
from planners.grid.lattice import direction_steps
from planners.grid.search_kernel import CLOSED, StrideGraph, search, tiny_grid_graph, warmup


def random_graph(rng: np.random.Generator, shape: tuple[int, ...], blocked: float,
                 connectivity: str = "full") -> StrideGraph:
    """A stride graph on a grid: random node rates, random blocked nodes (no edges), random lengths."""
    n = len(shape)
    steps = direction_steps(n, connectivity)
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(n)])
    N = int(np.prod(shape))
    coords = np.array(np.unravel_index(np.arange(N), shape)).T
    free = rng.random(N) >= blocked
    bits = np.zeros((N, (len(steps) + 7) // 8), np.uint8)
    for d, s in enumerate(steps):
        c = coords + s
        inside = np.all((c >= 0) & (c < np.array(shape)), axis=1)
        ok = inside & free
        ok[inside] &= free[(c[inside] @ strides)]
        bits[ok, d >> 3] |= np.uint8(1 << (d & 7))
    lengths = np.linalg.norm(steps, axis=1) * rng.uniform(0.5, 2.0)
    return StrideGraph(rng.uniform(0.0, 10.0, N), bits, steps @ strides, lengths)


def explicit_csr(g: StrideGraph, allowed: np.ndarray | None = None) -> csr_matrix:
    """The same graph as an explicit sparse matrix, edge by edge from the bits (independent of the kernel)."""
    rows, cols, w = [], [], []
    N = g.n_nodes
    for v in range(N):
        for d in range(len(g.dir_offset)):
            if (g.edge_bits[v, d >> 3] >> (d & 7)) & 1:
                u = v + int(g.dir_offset[d])
                if allowed is not None and not (allowed[u] and allowed[v]):
                    continue
                rows.append(v)
                cols.append(u)
                w.append(0.5 * (g.rate[v] + g.rate[u]) * g.dir_length[d])
    # explicit zeros would be dropped by csr_matrix; rates are > 0 almost surely, keep them anyway
    return csr_matrix((np.asarray(w), (rows, cols)), shape=(N, N))


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warmup()


@pytest.mark.parametrize("shape,connectivity", [((9, 11), "full"), ((6, 5, 7), "full"), ((7, 8), "axis"),
                                                ((5, 6, 4), "axis")])
@pytest.mark.parametrize("seed", range(4))
def test_exhaustive_costs_equal_scipy(shape, connectivity, seed):
    rng = np.random.default_rng(seed)
    g = random_graph(rng, shape, blocked=0.2, connectivity=connectivity)
    start = int(rng.integers(g.n_nodes))
    res = search(g, start, -1)
    ref = sp_dijkstra(explicit_csr(g), directed=True, indices=start)
    assert res.status == "complete"
    np.testing.assert_allclose(res.g, ref, rtol=1e-12, atol=0)
    # every node with a finite cost was closed exactly once (Dijkstra never re-opens)
    assert np.all((res.state == CLOSED) == np.isfinite(ref))
    assert res.reopened == 0
    assert res.expanded == int(np.isfinite(ref).sum())


@pytest.mark.parametrize("seed", range(6))
def test_goal_search_path_and_cost(seed):
    rng = np.random.default_rng(100 + seed)
    g = random_graph(rng, (8, 9, 7), blocked=0.15)
    A = explicit_csr(g)
    start, goal = (int(x) for x in rng.integers(g.n_nodes, size=2))
    ref = sp_dijkstra(A, directed=True, indices=start)
    res = search(g, start, goal)
    if not np.isfinite(ref[goal]):
        assert res.status == "unreachable" and res.path.size == 0 and res.cost == np.inf
        return
    assert res.found
    assert res.cost == pytest.approx(ref[goal], rel=1e-12)
    assert res.path[0] == start and res.path[-1] == goal
    # the path is made of existing edges and its cost is the sum of their costs
    total = sum(A[a, b] for a, b in zip(res.path[:-1], res.path[1:], strict=True))
    assert total == pytest.approx(res.cost, rel=1e-12)
    # the goal search stops early: never more expansions than the exhaustive one
    assert res.expanded <= search(g, start, -1).expanded


@pytest.mark.parametrize("seed", range(6))
def test_admissible_inconsistent_heuristic_reopens_and_stays_optimal(seed):
    """Thesis step 3b: a closed node reached more cheaply is re-opened, so A* stays exact."""
    rng = np.random.default_rng(200 + seed)
    g = random_graph(rng, (10, 10), blocked=0.1)
    A = explicit_csr(g)
    goal = int(np.flatnonzero(g.edge_bits.any(axis=1))[-1])  # the last node with an edge
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=goal)  # cost-to-go
    start = int(np.flatnonzero(np.isfinite(to_goal))[0])  # the first node that can reach the goal
    assert start != goal
    h = np.where(np.isfinite(to_goal), to_goal * rng.uniform(0, 1, g.n_nodes), np.inf)
    h[goal] = 0.0
    res = search(g, start, goal, heuristic=h)
    assert res.found
    assert res.cost == pytest.approx(to_goal[start], rel=1e-12)


def test_reopening_happens():
    """With admissible but inconsistent heuristics some closed nodes must be re-opened (and counted)."""
    rng = np.random.default_rng(7)
    count = 0
    for _ in range(30):
        g = random_graph(rng, (12, 12), blocked=0.0)
        to_goal = sp_dijkstra(explicit_csr(g).T.tocsr(), directed=True, indices=g.n_nodes - 1)
        h = to_goal * rng.uniform(0, 1, g.n_nodes)
        r = search(g, 0, g.n_nodes - 1, heuristic=h)
        assert r.cost == pytest.approx(to_goal[0], rel=1e-12)
        count += r.reopened
    assert count > 0


@pytest.mark.parametrize("seed", range(4))
def test_allowed_mask_is_the_induced_subgraph(seed):
    rng = np.random.default_rng(300 + seed)
    g = random_graph(rng, (9, 9, 5), blocked=0.1)
    allowed = rng.random(g.n_nodes) < 0.7
    start = int(np.flatnonzero(allowed)[0])
    res = search(g, start, -1, allowed=allowed)
    ref = sp_dijkstra(explicit_csr(g, allowed), directed=True, indices=start)
    np.testing.assert_allclose(res.g, ref, rtol=1e-12)
    assert not np.any(res.state[~allowed])


def test_tie_break_is_cost_then_index():
    """Equal costs are selected in order of node index, or of the given rank."""
    g = tiny_grid_graph((3, 3))
    g = StrideGraph(g.rate, g.edge_bits, g.dir_offset, np.ones_like(g.dir_length))  # unit steps
    res = search(g, 0, 8, trace=True)
    assert [s["select"][0] for s in res.trace] == [0, 1, 3, 4, 2, 5, 6, 7, 8]  # cost 1: 1, 3, 4; cost 2
    rank = np.array([8, 7, 6, 5, 4, 3, 2, 1, 0])  # reversed numbering, start keeps the highest
    rank[0], rank[8] = 0, 8
    res = search(g, 0, 8, rank=rank, trace=True)
    order = [s["select"][0] for s in res.trace]  # labels are ranks
    assert order == [0, 4, 5, 7, 1, 2, 3, 6, 8]  # cost 1 by rank (nodes 4, 3, 1), then cost 2 by rank


def test_statuses_timeout_limit_unreachable():
    rng = np.random.default_rng(1)
    g = random_graph(rng, (60, 60, 60), blocked=0.0)
    res = search(g, 0, g.n_nodes - 1, deadline=time.perf_counter() - 1.0, chunk=1000)
    assert res.status == "timeout" and not res.found and res.path.size == 0
    assert res.expanded == 1000  # one chunk, then the deadline check
    res = search(g, 0, g.n_nodes - 1, max_expansions=500)
    assert res.status == "limit" and res.expanded == 500
    # a blocked wall: the goal is unreachable
    bits = g.edge_bits.copy()
    coords = np.array(np.unravel_index(np.arange(g.n_nodes), (60, 60, 60))).T
    wall = coords[:, 0] == 30
    bits[wall] = 0
    for d in range(len(g.dir_offset)):  # and the edges into the wall
        u = np.arange(g.n_nodes) + g.dir_offset[d]
        into = (u >= 0) & (u < g.n_nodes)
        into[into] &= wall[u[into]]
        bits[into, d >> 3] &= np.uint8(~(1 << (d & 7)) & 0xFF)
    res = search(StrideGraph(g.rate, bits, g.dir_offset, g.dir_length), 0, g.n_nodes - 1)
    assert res.status == "unreachable"
    assert res.expanded == 30 * 3600


def test_search_memory_measured_is_21_bytes_per_node_plus_a_small_heap():
    """Peak memory allocated during a search, measured by tracemalloc (numpy's allocations are traced;
    the kernel allocates nothing itself): (g, rate) 16 + parent direction 1 + heap position (and state)
    4 bytes per node, and a heap that grows with OPEN instead of one entry per node (12 bytes more per
    node)."""
    rng = np.random.default_rng(2)
    g = random_graph(rng, (60, 60, 60), blocked=0.0)
    N = g.n_nodes
    gc.collect()
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        res = search(g, 0, N - 1)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert res.found
    assert 21 * N <= peak <= 26 * N
    assert abs(res.search_bytes - peak) <= 0.1 * peak  # the self-reported figure is close to the measured one


def test_heap_growth_keeps_the_costs(monkeypatch):
    """A heap that starts with one entry and doubles many times gives scipy's costs."""
    monkeypatch.setattr(search_kernel, "HEAP_START", 1)
    rng = np.random.default_rng(3)
    g = random_graph(rng, (12, 11, 10), blocked=0.1)
    start = int(rng.integers(g.n_nodes))
    res = search(g, start, -1)
    ref = sp_dijkstra(explicit_csr(g), directed=True, indices=start)
    np.testing.assert_allclose(res.g, ref, rtol=1e-12, atol=0)
    assert res.search_bytes > 21 * g.n_nodes


def test_bad_input_raises():
    g = tiny_grid_graph((3, 3))
    with pytest.raises(ValueError):
        search(g, 9, 0)
    with pytest.raises(ValueError):
        search(g, 0, 8, heuristic=np.zeros(4))
    with pytest.raises(ValueError):
        search(g, 0, 8, weight=-1.0)
    with pytest.raises(ValueError):
        search(tiny_grid_graph((70, 70)), 0, 1, trace=True)


def test_warmup_compiles_every_variant_the_planners_use():
    """After warmup no planner's call compiles anything new, and each variant gives scipy's costs."""
    warmup()
    compiled = len(search_kernel._run.signatures)
    rng = np.random.default_rng(4)
    g = random_graph(rng, (7, 6, 5), blocked=0.1)
    A = explicit_csr(g)
    start, goal = 0, g.n_nodes - 1
    ref = sp_dijkstra(A, directed=True, indices=start)
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=goal)
    h = np.where(np.isfinite(to_goal), 0.5 * to_goal, np.inf)
    allowed = np.ones(g.n_nodes, np.uint8)
    np.testing.assert_allclose(search(g, start, -1).g, ref, rtol=1e-12)  # heuristic tables
    costs = [search(g, start, goal).cost,  # dijkstra
             search(g, start, goal, heuristic=h).cost,  # astar
             search(g, start, goal, allowed=allowed).cost,  # modified_dijkstra's corridor
             search(g, start, goal, heuristic=h, allowed=allowed).cost]
    if np.isfinite(ref[goal]):
        np.testing.assert_allclose(costs, ref[goal], rtol=1e-12)
        wa = search(g, start, goal, heuristic=h, weight=2.0, reopen=False)  # weighted astar
        assert ref[goal] - 1e-9 <= wa.cost <= 2.0 * ref[goal] + 1e-9
    assert len(search_kernel._run.signatures) == compiled


@pytest.mark.parametrize("seed", range(6))
def test_weighted_without_reopening_keeps_the_bound(seed):
    """reopen=False: CLOSED is final, nothing is re-opened, and with a consistent heuristic
    (exact cost-to-go, scaled down) the cost stays within weight x optimum."""
    rng = np.random.default_rng(300 + seed)
    g = random_graph(rng, (9, 8, 7), blocked=0.1)
    A = explicit_csr(g)
    start, goal = (int(x) for x in rng.integers(g.n_nodes, size=2))
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=goal)  # exact cost-to-go: consistent
    if not np.isfinite(to_goal[start]):
        return
    h = 0.9 * to_goal  # scaled: still consistent
    opt = search(g, start, goal).cost
    for w in (1.5, 3.0):
        res = search(g, start, goal, heuristic=h, weight=w, reopen=False)
        assert res.found and res.reopened == 0
        assert opt - 1e-9 <= res.cost <= w * opt + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_several_starts_and_goals_equal_scipy_with_virtual_nodes(seed):
    """Start and goal connectors: a virtual source and goal, as scipy sees them (two extra nodes)."""
    rng = np.random.default_rng(300 + seed)
    g = random_graph(rng, (8, 9, 7), blocked=0.15)
    N = g.n_nodes
    starts = rng.choice(N, 5, replace=False)
    goals = rng.choice(N, 4, replace=False)
    sc, gc = rng.uniform(0, 20, 5), rng.uniform(0, 20, 4)
    A = explicit_csr(g).tolil()
    A.resize((N + 2, N + 2))
    for v, c in zip(starts, sc, strict=True):
        A[N, v] = c
    for v, c in zip(goals, gc, strict=True):
        A[v, N + 1] = c
    ref = sp_dijkstra(A.tocsr(), directed=True, indices=N)[N + 1]
    h = sp_dijkstra(A.tocsr().T, directed=True, indices=N + 1)[:N]  # exact cost-to-go: admissible
    for kw in ({}, {"heuristic": np.where(np.isfinite(h), h, np.inf)}):
        res = search(g, starts, goals, start_cost=sc, goal_cost=gc, **kw)
        if not np.isfinite(ref):
            assert res.status == "unreachable" and res.goal_node == -1
            continue
        assert res.found and res.goal_node in goals and res.path[0] in starts and res.path[-1] == res.goal_node
        total = res.cost + gc[list(goals).index(res.goal_node)]
        assert total == pytest.approx(ref, rel=1e-12)
        # the path's own cost: its start connector plus its edges
        edges = sum(explicit_csr(g)[a, b] for a, b in zip(res.path[:-1], res.path[1:], strict=True))
        assert res.cost == pytest.approx(sc[list(starts).index(res.path[0])] + edges, rel=1e-12)
    # one start and one goal given as sequences: the single-goal search's answer
    one = search(g, [int(starts[0])], [int(goals[0])], start_cost=[0.0], goal_cost=[0.0])
    single = search(g, int(starts[0]), int(goals[0]))
    assert one.status == single.status and (not single.found or one.cost == pytest.approx(single.cost, rel=1e-12))


def _scipy_path(pred: np.ndarray, start: int, goal: int) -> list[int]:
    out = [goal]
    while out[-1] != start:
        out.append(int(pred[out[-1]]))
    return out[::-1]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("heap_start", [search_kernel.HEAP_START, 1])
def test_paths_equal_scipy_predecessors_where_the_optimum_is_unique(seed, heap_start, monkeypatch):
    """Random real rates make the optimum unique (almost surely): every variant (plain, heuristic,
    corridor mask, a heap grown from one entry) returns scipy's predecessor path and cost."""
    monkeypatch.setattr(search_kernel, "HEAP_START", heap_start)
    rng = np.random.default_rng(400 + seed)
    g = random_graph(rng, (9, 8, 7), blocked=0.1)
    A = explicit_csr(g)
    start, goal = (int(x) for x in rng.integers(g.n_nodes, size=2))
    dist, pred = sp_dijkstra(A, directed=True, indices=start, return_predecessors=True)
    if not np.isfinite(dist[goal]) or start == goal:
        return
    ref = _scipy_path(pred, start, goal)
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=goal)
    h = np.where(np.isfinite(to_goal), 0.7 * to_goal, np.inf)
    for kw in ({}, {"heuristic": h}, {"allowed": np.ones(g.n_nodes, np.uint8)}):
        res = search(g, start, goal, **kw)
        assert res.cost == pytest.approx(dist[goal], rel=1e-12)
        assert res.path.tolist() == ref


def test_shipped_lattice_path_equals_scipy():
    """The thesis-lift lattice at 10 deg (26 neighbours): the kernel's path and cost are scipy's on the same edges."""
    from benchmarks.scenarios import load_scenario
    from planners.grid.grid_planners import _connect
    from planners.grid.lattice import build_lattice

    problem = load_scenario("thesis-lift")
    lat = build_lattice(problem, float(np.deg2rad(10.0)))
    ends = _connect(problem, lat, None)
    rows, cols, w = [], [], []
    for d in range(len(lat.steps)):  # the edges from the bits, direction by direction
        v = np.flatnonzero((lat.edge_bits[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1))
        u = v + lat.dir_offset[d]
        rows.append(v)
        cols.append(u)
        w.append(0.5 * (lat.rate[v] + lat.rate[u]) * lat.dir_length[d])
    A = csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(lat.n_nodes,) * 2)
    dist, pred = sp_dijkstra(A, directed=True, indices=ends.s0, return_predecessors=True)
    res = search(lat.graph(), ends.s0, ends.g0)
    assert res.cost == pytest.approx(dist[ends.g0], rel=1e-12)
    assert res.path.tolist() == _scipy_path(pred, ends.s0, ends.g0)


@pytest.mark.parametrize("res_deg", [8.0, 12.0])
def test_closed_bitmap_changes_no_cost_path_or_count(res_deg, monkeypatch):
    """The extended stencil's Dijkstra skips closed neighbours by a bitmap: on the shelf lattice (obstacles,
    so some nodes are blocked), every g, the path and the expansion count equal the search that reads g, and
    the goal's cost equals scipy's on the same edges (costed by the exact model, edge by edge)."""
    from benchmarks.scenarios import load_scenario
    from planners.grid.exact_edges import edge_costs_of
    from planners.grid.lattice import build_lattice

    problem = load_scenario("shelf")
    lat = build_lattice(problem, float(np.deg2rad(res_deg)), "extended")
    g = lat.graph()
    assert search_kernel.use_closed_bitmap(g)
    valid = np.flatnonzero(lat.valid)
    start, goal = int(valid[0]), int(valid[-1])
    with_map = search(g, start, -1)
    to_goal = search(g, start, goal)
    monkeypatch.setattr(search_kernel, "use_closed_bitmap", lambda graph: False)
    plain = search(g, start, -1)
    plain_goal = search(g, start, goal)
    assert np.array_equal(with_map.g, plain.g) and with_map.expanded == plain.expanded
    assert with_map.generated == plain.generated
    assert to_goal.path.tolist() == plain_goal.path.tolist() and to_goal.cost == plain_goal.cost
    bits = np.unpackbits(lat.edge_bits, axis=1, bitorder="little")[:, :len(lat.steps)]
    vs, ds = np.nonzero(bits)
    w = edge_costs_of(g.exact, vs.astype(np.int64), ds.astype(np.int64))
    A = csr_matrix((np.maximum(w, 1e-300), (vs, vs + lat.dir_offset[ds])), shape=(lat.n_nodes,) * 2)
    ref = sp_dijkstra(A, directed=True, indices=start)
    np.testing.assert_allclose(with_map.g, ref, rtol=1e-12, atol=1e-250)


@pytest.mark.parametrize("seed", range(4))
def test_compact_layout_equals_scipy(seed, monkeypatch):
    """The layout of large lattices (rates read from the graph, and a relaxation that first bounds the cost
    with the neighbour's rate at 0), forced on small random graphs: scipy's costs from every start, and its
    predecessor path with and without a heuristic (which re-opens) and a corridor mask."""
    monkeypatch.setattr(search_kernel, "COMPACT_NODES", 0)
    rng = np.random.default_rng(700 + seed)
    g = random_graph(rng, (9, 8, 7), blocked=0.15)
    assert search_kernel.use_compact(g)
    A = explicit_csr(g)
    start, goal = (int(x) for x in rng.integers(g.n_nodes, size=2))
    dist, pred = sp_dijkstra(A, directed=True, indices=start, return_predecessors=True)
    np.testing.assert_allclose(search(g, start, -1).g, dist, rtol=1e-12, atol=0)
    if not np.isfinite(dist[goal]) or start == goal:
        return
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=goal)
    for h in (None, np.where(np.isfinite(to_goal), 0.7 * to_goal, np.inf),
              np.where(np.isfinite(to_goal), rng.uniform(0.0, 1.0, g.n_nodes) * to_goal, np.inf)):
        for allowed in (None, np.ones(g.n_nodes, np.uint8)):
            res = search(g, start, goal, heuristic=h, allowed=allowed)
            assert res.cost == pytest.approx(dist[goal], rel=1e-12)
            assert res.path.tolist() == _scipy_path(pred, start, goal)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ranked", [False, True])
def test_heap_pops_in_key_then_index_order(seed, ranked):
    """The 4-ary heap's sifts (the bottom-up sift-down included), driven as the kernel drives them: pushes,
    decreases of keys on the heap and pops, with many equal keys. The pops must come out in the order of
    Python's ``sorted`` over (key, index) (or (key, rank)) of the entries present at each pop."""
    rng = np.random.default_rng(seed)
    n = 400
    rank = rng.permutation(n).astype(np.int64) if ranked else None
    hk = np.empty(n + 1)
    hv = np.empty(n + 1, np.int32)
    pos = np.full(n, -1, np.int32)
    size = 0
    keys: dict[int, float] = {}
    popped = []
    oracle = []
    for _ in range(3000):
        op = rng.random()
        if op < 0.45:  # push a node not on the heap, or decrease the key of one that is
            v = int(rng.integers(n))
            k = float(rng.integers(0, 40))  # small integers: ties are frequent
            if v in keys:
                if k < keys[v]:
                    keys[v] = k
                    search_kernel._sift_up(hk, hv, pos, rank, int(pos[v]), k, v)
            else:
                keys[v] = k
                size += 1
                search_kernel._sift_up(hk, hv, pos, rank, size - 1, k, v)
        elif size > 0:  # pop, as _run does: the last entry placed by the sift-down from the root
            order = sorted(keys, key=lambda u: (keys[u], u if rank is None else int(rank[u])))
            oracle.append(order[0])
            v = int(hv[0])
            popped.append(v)
            size -= 1
            if size > 0:
                search_kernel._sift_down(hk, hv, pos, rank, 0, size, float(hk[size]), int(hv[size]))
            pos[v] = -2
            del keys[v]
        for slot in range(size):  # every node's recorded slot holds it
            assert pos[hv[slot]] == slot
    assert len(popped) > 500
    assert popped == oracle

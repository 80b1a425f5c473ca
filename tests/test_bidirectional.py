"""Bidirectional Dijkstra against scipy's Dijkstra on the identical graph, and against the forward kernel."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from planners.grid import bidirectional as bd
from planners.grid.bidirectional import reverse_directions, search_bidirectional, use_bidirectional
from planners.grid.search_kernel import StrideGraph, search, tiny_grid_graph, warmup
from tests.test_search_kernel import explicit_csr, random_graph


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warmup()


def _with_virtual_ends(g: StrideGraph, starts, sc, goals, gc) -> csr_matrix:
    """The graph plus a virtual source N (edges to the starts) and a virtual goal N + 1 (edges from the goals)."""
    N = g.n_nodes
    A = explicit_csr(g).tolil()
    A.resize((N + 2, N + 2))
    for v, c in zip(starts, sc, strict=True):
        A[N, v] = min(c, A[N, v]) if A[N, v] else c
    for v, c in zip(goals, gc, strict=True):
        A[v, N + 1] = min(c, A[v, N + 1]) if A[v, N + 1] else c
    return A.tocsr()


def _edge_cost(g: StrideGraph, a: int, b: int) -> float:
    """The trapezoid cost of the edge a -> b, found from the bits (independent of the search)."""
    for d in range(len(g.dir_offset)):
        if a + int(g.dir_offset[d]) == b and (g.edge_bits[a, d >> 3] >> (d & 7)) & 1:
            return 0.5 * (g.rate[a] + g.rate[b]) * g.dir_length[d]
    raise AssertionError(f"{a} -> {b} is not an edge")


@pytest.mark.parametrize("parallel", [True, False])
@pytest.mark.parametrize("shape,connectivity", [((8, 9, 7), "full"), ((9, 11), "full"), ((7, 6, 8), "extended"),
                                                ((6, 7, 5), "axis")])
@pytest.mark.parametrize("seed", range(5))
def test_cost_equals_scipy_with_virtual_ends(seed, shape, connectivity, parallel, monkeypatch):
    """Several starts and goals with connector costs; rounds of 7 expansions so that the halves meet
    across many rounds (and a round boundary falls between every kind of meeting)."""
    monkeypatch.setattr(bd, "ROUND", 7)
    rng = np.random.default_rng(500 + seed)
    g = random_graph(rng, shape, blocked=0.15, connectivity=connectivity)
    N = g.n_nodes
    starts = rng.choice(N, 4, replace=False)
    goals = rng.choice(N, 3, replace=False)
    sc, gc = rng.uniform(0, 20, 4), rng.uniform(0, 20, 3)
    ref = sp_dijkstra(_with_virtual_ends(g, starts, sc, goals, gc), directed=True, indices=N)[N + 1]
    res = search_bidirectional(g, starts, goals, start_cost=sc, goal_cost=gc, parallel=parallel)
    if not np.isfinite(ref):
        assert res.status == "unreachable" and res.goal_node == -1 and res.path.size == 0
        return
    assert res.found and res.path[0] in starts and res.path[-1] == res.goal_node and res.goal_node in goals
    total = res.cost + gc[list(goals).index(res.goal_node)]
    assert total == pytest.approx(ref, rel=1e-12)
    # the path is a real path of the graph, and its cost is its start connector plus its edges
    edges = sum(_edge_cost(g, int(a), int(b)) for a, b in zip(res.path[:-1], res.path[1:], strict=True))
    assert res.cost == pytest.approx(sc[list(starts).index(res.path[0])] + edges, rel=1e-12)
    # random real rates make the optimum unique: the forward kernel's path, and its cost bit for bit
    fwd = search(g, starts, goals, start_cost=sc, goal_cost=gc)
    assert res.path.tolist() == fwd.path.tolist()
    assert res.cost == fwd.cost
    assert res.expanded == res.extra["expanded_forward"] + res.extra["expanded_backward"]


def test_unreachable_behind_a_wall():
    g = tiny_grid_graph((6, 7, 5))
    coords = np.array(np.unravel_index(np.arange(g.n_nodes), (6, 7, 5))).T
    wall = coords[:, 1] == 3
    bits = g.edge_bits.copy()
    for d, off in enumerate(g.dir_offset):  # drop every edge into or out of the wall plane
        u = np.arange(g.n_nodes) + off
        has = (bits[:, d >> 3] >> (d & 7)) & 1 == 1
        bad = has & (wall | wall[np.clip(u, 0, g.n_nodes - 1)])
        bits[bad, d >> 3] &= np.uint8(~(1 << (d & 7)) & 0xFF)
    g2 = StrideGraph(g.rate, bits, g.dir_offset, g.dir_length)
    a, b = 0, g.n_nodes - 1
    for parallel in (True, False):
        res = search_bidirectional(g2, [a], [b], start_cost=[0.0], goal_cost=[0.0], parallel=parallel)
        assert res.status == "unreachable" and not np.isfinite(res.cost)
    assert search(g2, a, b).status == "unreachable"


def test_start_equal_to_goal_is_a_node_meeting():
    g = tiny_grid_graph((5, 5, 5))
    res = search_bidirectional(g, [62], [62], start_cost=[1.5], goal_cost=[2.0])
    assert res.found and res.path.tolist() == [62] and res.cost == 1.5 and res.extra["meeting"] == (62, 62)


def test_deterministic_across_runs(monkeypatch):
    """The scans run when neither half writes, so two parallel runs agree in everything they report."""
    monkeypatch.setattr(bd, "ROUND", 11)
    rng = np.random.default_rng(7)
    g = random_graph(rng, (10, 11, 9), blocked=0.1)
    args = dict(start_cost=[0.0], goal_cost=[0.0])
    a = search_bidirectional(g, [3], [g.n_nodes - 5], **args)
    b = search_bidirectional(g, [3], [g.n_nodes - 5], **args)
    assert a.found
    assert (a.cost, a.path.tolist(), a.expanded, a.generated, a.extra["rounds"], a.extra["meeting"]) == \
        (b.cost, b.path.tolist(), b.expanded, b.generated, b.extra["rounds"], b.extra["meeting"])


def test_expansion_cap_and_deadline():
    g = tiny_grid_graph((12, 12, 12))
    capped = search_bidirectional(g, [0], [g.n_nodes - 1], start_cost=[0.0], goal_cost=[0.0], max_expansions=10)
    assert capped.status == "limit" and capped.expanded <= 10
    late = search_bidirectional(g, [0], [g.n_nodes - 1], start_cost=[0.0], goal_cost=[0.0], deadline=0.0)
    assert late.status == "timeout"


def test_reverse_directions_and_the_auto_rule(monkeypatch):
    g = tiny_grid_graph((6, 6, 6))
    rev = reverse_directions(g.dir_offset)
    assert rev is not None and np.array_equal(g.dir_offset[rev], -g.dir_offset)
    assert reverse_directions(np.array([1, 2, -1])) is None  # 2 has no opposite
    assert reverse_directions(np.array([1, -1, 1])) is None  # an offset repeated
    assert not use_bidirectional(g, "auto")  # 216 nodes: below MIN_NODES
    assert use_bidirectional(g, "bidirectional") and not use_bidirectional(g, "forward")
    monkeypatch.setattr(bd, "MIN_NODES", 100)
    assert use_bidirectional(g, "auto")
    monkeypatch.setattr(bd.sk, "COMPACT_NODES", 100)  # large lattices too: their halves' state is committed lazily
    assert use_bidirectional(g, "auto")
    with pytest.raises(ValueError, match="search_direction"):
        use_bidirectional(g, "sideways")


@pytest.mark.parametrize("connectivity", ["full", "extended"])
@pytest.mark.parametrize("scenario,res_deg", [("thesis-lift", 10.0), ("shelf", 10.0), ("two-link", 4.0)])
def test_dijkstra_planner_directions_agree(scenario, res_deg, connectivity):
    """The planner's two directions on shipped lattices (the exact closed-form edge costs included): the
    same waypoints, and the cost within rounding (the closed form differs in the last bits by direction)."""
    from benchmarks.scenarios import load_scenario
    from planners.base import Budget, get_planner

    problem = load_scenario(scenario)
    plans = {d: get_planner("dijkstra", resolution_deg=res_deg, connectivity=connectivity,
                            search_direction=d).plan(problem, Budget(time_limit_s=120))
             for d in ("forward", "bidirectional")}
    f, b = plans["forward"], plans["bidirectional"]
    assert f.status.value == b.status.value == "exact"
    assert b.stats["search_direction"] == "bidirectional" and f.stats["search_direction"] == "forward"
    np.testing.assert_array_equal(f.waypoints, b.waypoints)
    assert b.cost == pytest.approx(f.cost, rel=1e-12)
    with pytest.raises(ValueError, match="search_direction"):
        get_planner("dijkstra", search_direction="both")


@pytest.mark.parametrize("seed", range(3))
def test_reach_map_is_the_touched_blocks_dilated_by_the_neighbourhood(seed):
    """reach[k] = 1 exactly when a node of block k has itself or a neighbour in a touched block
    (the scan skips a node on reach = 0), by brute force over every node and direction."""
    from planners.grid.bidirectional import _dilate, reach_offsets
    from planners.grid.lattice import direction_steps
    from planners.grid.search_kernel import TOUCH_SHIFT

    rng = np.random.default_rng(seed)
    shape = (7, 9, 150)
    steps = direction_steps(3, "extended")
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    off = steps @ strides
    N = int(np.prod(shape))
    nb = (N >> TOUCH_SHIFT) + 1
    touched = (rng.random(nb) < 0.05).astype(np.uint8)
    seen, reach = np.zeros_like(touched), np.zeros_like(touched)
    _dilate(touched, seen, reach, reach_offsets(off))
    v = np.arange(N)
    near = np.zeros(nb, bool)
    for o in np.concatenate([[0], off]):
        u = v + o
        ok = (u >= 0) & (u < N)
        hit = touched[u[ok] >> TOUCH_SHIFT] == 1
        near[(v[ok] >> TOUCH_SHIFT)[hit]] = True
    assert np.all(reach[near] == 1)  # sound: never skips a node that could meet
    assert np.all(seen == touched)


def test_lazily_committed_state_equals_the_eager_one(monkeypatch):
    """The compact layout's state, initialised block by block where each half reaches, gives the search
    of the eagerly initialised layout: the same cost, path, counts, and (once completed) the same
    forward g, states and parents everywhere; ends far from most of a long lattice leave most blocks
    of both halves never initialised."""
    from planners.grid import search_kernel as sk

    rng = np.random.default_rng(11)
    g = random_graph(rng, (3000, 5, 5), blocked=0.1)  # 75 k nodes, 73 blocks of 1024 (25 rows of 5 x 5 each)
    a = int(np.ravel_multi_index((100, 2, 2), (3000, 5, 5)))
    b = int(np.ravel_multi_index((400, 2, 2), (3000, 5, 5)))
    args = dict(start_cost=[0.0], goal_cost=[0.0])
    monkeypatch.setattr(sk, "COMPACT_NODES", 1 << 40)
    eager = search_bidirectional(g, [a], [b], **args)
    monkeypatch.setattr(sk, "COMPACT_NODES", 0)
    lazy = search_bidirectional(g, [a], [b], **args)
    assert eager.found and lazy.found
    assert eager.extra["committed_forward"] == 1.0
    assert lazy.extra["committed_forward"] < 0.25 and lazy.extra["committed_backward"] < 0.25
    assert (lazy.cost, lazy.path.tolist(), lazy.expanded, lazy.generated, lazy.extra["meeting"]) == \
        (eager.cost, eager.path.tolist(), eager.expanded, eager.generated, eager.extra["meeting"])
    assert np.array_equal(lazy.g, eager.g) and np.array_equal(lazy.state, eager.state)
    assert np.array_equal(lazy.parent, eager.parent)
    assert lazy.cost == search(g, a, b).cost

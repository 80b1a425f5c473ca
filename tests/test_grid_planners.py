"""dijkstra, astar and modified_dijkstra on the joint lattice: against scipy on explicitly built graphs,
cost rulers, pruning, bounded suboptimality, statuses, options and the ``liftbench plan`` CLI."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from dataclasses import dataclass

import geometry_oracle as oracle
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from benchmarks.scenarios import list_scenarios, load_scenario
from dynamics.arm import PlanarArm
from planners import Budget, PlannerOptionError, PlanStatus, get_planner
from planners.grid.lattice import build_lattice, direction_steps, lattice_shape, warmup
from planners.problem import Problem

STAT_KEYS = ("expanded", "generated", "reopened", "lattice_nodes", "valid_fraction", "search_bytes",
             "build_time_s", "search_time_s")


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warmup()


# ----------------------------------------------------------------------------- a random-field problem


@dataclass
class FieldProblem(Problem):
    """A test double: a smooth random cost rate and randomly blocked lattice nodes.

    c(q) = 1 + sum_k a_k (1 + cos(w_k . q + p_k)) > 0, so |c''| <= sum_k a_k |w_k|^2 along any
    unit-speed line. A configuration is invalid when its nearest node of the lattice at
    ``grid_rad`` is blocked. Its motions are valid when both ends are and the stock certified check
    (bounds; torque limits of 1e6 N·m never bind) accepts them: the blocked cells act on nodes only.
    """

    field_a: np.ndarray | None = None
    field_w: np.ndarray | None = None
    field_p: np.ndarray | None = None
    blocked: np.ndarray | None = None
    grid_rad: float = 0.1

    def is_valid(self, q):
        q = np.asarray(q, dtype=float)
        ok = self.in_bounds(q)
        k = np.rint((q - self.q_min) / self.grid_rad).astype(np.int64)
        k = np.clip(k, 0, np.array(self.blocked.shape) - 1)
        return ok & ~self.blocked[tuple(np.moveaxis(k, -1, 0))]

    def motion_valid(self, qa, qb):
        return self.is_valid(qa) & self.is_valid(qb) & super().motion_valid(qa, qb)

    def static_cost_rate(self, q):
        q = np.asarray(q, dtype=float)
        phase = q @ self.field_w.T + self.field_p
        return 1.0 + np.sum(self.field_a * (1.0 + np.cos(phase)), axis=-1)

    def rate_second_derivative_bound(self) -> float:
        return float(np.sum(self.field_a * np.sum(self.field_w**2, axis=1)))


def field_problem(seed: int, n: int, blocked: float = 0.2, k: int = 4) -> FieldProblem:
    rng = np.random.default_rng(seed)
    delta = 0.1
    q_min = np.full(n, -0.6 if n == 3 else -1.0)
    q_max = -q_min + rng.uniform(0, 0.05, n)  # spans not a multiple of delta
    shape = lattice_shape(q_min, q_max, delta)
    bl = rng.random(shape) < blocked
    start = q_min + rng.uniform(0.0, 0.3, n)
    goal = q_max - rng.uniform(0.0, 0.3, n)
    for q in (start, goal):  # keep the ends' own cells free
        bl[tuple(np.clip(np.rint((q - q_min) / delta).astype(int), 0, np.array(shape) - 1))] = False
    arm = PlanarArm([0.3] * n, [1.0] * n)
    return FieldProblem(
        arm=arm, q_min=q_min, q_max=q_max, tau_max=np.full(n, 1e6), start=start, goal=goal,
        motion_resolution_rad=1.5 * delta, cost_step_rad=0.01, name=f"field-{seed}",
        field_a=rng.uniform(0, 5, k), field_w=rng.normal(0, 2, (k, n)), field_p=rng.uniform(0, 2 * np.pi, k),
        blocked=bl, grid_rad=delta,
    )


def explicit_reference(problem: Problem, delta: float, connectivity: str = "full") -> float:
    """Optimal lattice cost by scipy on a graph built here, node by node and edge by edge."""
    shape = lattice_shape(problem.q_min, problem.q_max, delta)
    N = int(np.prod(shape))
    coords = np.array(list(itertools.product(*[range(m) for m in shape])))
    Q = problem.q_min + coords * delta
    valid = np.asarray(problem.is_valid(Q))
    rate = problem.static_cost_rate(Q)
    steps = direction_steps(len(shape), connectivity)
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(len(shape))])
    rows, cols = [], []
    for s in steps:
        c = coords + s
        inside = np.all((c >= 0) & (c < np.array(shape)), axis=1)
        v = np.flatnonzero(inside & valid)
        u = c[v] @ strides
        keep = valid[u]
        rows.append(v[keep])
        cols.append(u[keep])
    a, b = np.concatenate(rows), np.concatenate(cols)
    ok = np.asarray(problem.motion_valid(Q[a], Q[b]))
    a, b = a[ok], b[ok]
    w = 0.5 * (rate[a] + rate[b]) * np.linalg.norm(Q[a] - Q[b], axis=1)
    # a virtual source S = N and goal G = N + 1, joined to every valid node of the 3^n block around
    # the node nearest to the start / goal whose straight segment is valid (else to the nearest
    # valid node, if that segment is valid), at the trapezoid cost
    rows, cols, ws = [a], [b], [w]
    for which, q in ((N, problem.start), (N + 1, problem.goal)):
        kr = np.clip(np.rint((q - problem.q_min) / delta), 0, np.array(shape) - 1)
        near = np.flatnonzero(np.all(np.abs(coords - kr) <= 1, axis=1) & valid)
        near = near[np.asarray(problem.motion_valid(q, Q[near]), dtype=bool)] if near.size else near
        if near.size == 0:
            d = np.where(valid, np.linalg.norm(Q - q, axis=1), np.inf)
            i = int(np.argmin(d))
            if not np.isfinite(d[i]) or not problem.motion_valid(q, Q[i]):
                return float("nan")
            near = np.array([i])
        c2 = problem.static_cost_rate(Q[near])
        cq = problem.static_cost_rate(q)
        cost = 0.5 * (cq + c2) * np.linalg.norm(Q[near] - q, axis=1)
        rows.append(np.full(near.size, which) if which == N else near)
        cols.append(near if which == N else np.full(near.size, which))
        ws.append(cost)
    A = csr_matrix((np.concatenate(ws), (np.concatenate(rows), np.concatenate(cols))), shape=(N + 2, N + 2))
    dist = sp_dijkstra(A, directed=True, indices=N)
    return float(dist[N + 1])


def ruler_tolerance(waypoints: np.ndarray, c2: float) -> float:
    """Guaranteed bound on |one-piece trapezoid sum - problem.path_static_cost| along a polyline.

    Each is the trapezoid rule for the integral of c along the segment (one piece of length h,
    resp. p >= 1 pieces): error <= h^3 |c''| / 12 resp. h^3 |c''| / (12 p^2), so their difference
    is at most h^3 |c''| / 6 per segment.
    """
    h = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    return float(np.sum(h**3) * c2 / 6)


def arm_rate_second_derivative_bound(problem: Problem) -> float:
    """|d^2 c / ds^2| along any unit-speed joint-space line, c = sum_i w_i^2 tau_i^2 + lw.

    phi_j' = sum_{l<=j} u_l so |phi_j'| <= sqrt(j), |phi_j''| = 0; with tau_i = sum_{j>=i} k_j cos phi_j:
    |tau_i| <= T0_i = sum |k_j|, |tau_i'| <= T1_i = sum |k_j| sqrt(j), |tau_i''| <= T2_i = sum |k_j| j, and
    c'' = sum_i 2 w_i^2 (tau_i'^2 + tau_i tau_i'').
    """
    k = np.abs(problem.arm.gravity_coefficients())
    j = np.arange(1, problem.n + 1)
    T0 = np.cumsum(k[::-1])[::-1]
    T1 = np.cumsum((k * np.sqrt(j))[::-1])[::-1]
    T2 = np.cumsum((k * j)[::-1])[::-1]
    return float(np.sum(2 * problem.torque_weight**2 * (T1**2 + T0 * T2)))


def assert_lattice_edges_match_oracle(problem: Problem, lat, count: int, seed: int = 0) -> None:
    """The lattice's edges against the independent oracle (tests/geometry_oracle.py, 0.01 deg samples).

    The ``count`` present edges whose ends are nearest an obstacle or a torque limit are valid at
    every oracle sample; ``count`` random absent edges between valid nodes are rejected by the
    certified check too, each with an oracle-confirmed witness or below its tolerance.
    """
    rng = np.random.default_rng(seed)
    v = rng.choice(np.flatnonzero(lat.valid), size=min(20 * count, int(lat.valid.sum())), replace=False)
    d = rng.integers(0, len(lat.steps), v.size)
    c = lat.coords(v) + lat.steps[d]
    inside = np.all((c >= 0) & (c < np.array(lat.shape)), axis=1)
    v, d, c = v[inside], d[inside], c[inside]
    u = lat.index(c)
    keep = lat.valid[u] == 1
    v, d, u = v[keep], d[keep], u[keep]
    present = ((lat.edge_bits[v, d >> 3] >> (d & 7).astype(np.uint8)) & 1).astype(bool)
    qa, qb = lat.config(v), lat.config(u)
    margin = np.min(problem.tau_max - np.abs(problem.arm.static_torques(qa)), axis=1) / np.max(problem.tau_max)
    if problem.obstacles:
        margin = np.minimum(margin, problem.clearance(qa))
    near = np.flatnonzero(present)[np.argsort(margin[present])[:count]]
    assert near.size == count
    assert np.all(oracle.motion_report(problem, qa[near], qb[near])["valid"])
    absent = np.flatnonzero(~present)[:count]
    if absent.size:
        verdict, _ = oracle.check_motions(problem, qa[absent], qb[absent])
        assert not np.any(verdict == 1)  # the lattice left out no edge the certified check accepts


def one_piece_cost(problem: Problem, w: np.ndarray) -> float:
    c = problem.static_cost_rate(w)
    return float(np.sum(0.5 * (c[:-1] + c[1:]) * np.linalg.norm(np.diff(w, axis=0), axis=1)))


# ----------------------------------------------------------------------------- exactness against scipy


@pytest.mark.parametrize("n,seed", [(2, s) for s in range(5)] + [(3, s) for s in range(4)])
def test_random_lattices_equal_scipy(n, seed):
    problem = field_problem(seed, n)
    ref = explicit_reference(problem, 0.1)
    plans = {}
    for name, opts in (("dijkstra", {}), ("astar", {"weight": 1.0})):
        # resolution 0.1 rad, given in degrees at the planner's edge
        plan = get_planner(name, resolution_deg=float(np.rad2deg(0.1)), **opts).plan(problem)
        plans[name] = plan
        if not np.isfinite(ref):
            assert plan.status is PlanStatus.FAILED and plan.message
            continue
        assert plan.status is PlanStatus.EXACT, plan.message
        assert plan.cost == pytest.approx(ref, rel=1e-9)
        w = plan.waypoints
        np.testing.assert_array_equal(w[0], problem.start)
        np.testing.assert_array_equal(w[-1], problem.goal)
        assert problem.path_valid(w)
        # the reported cost is the one-piece trapezoid along the returned polyline ...
        assert one_piece_cost(problem, w) == pytest.approx(plan.cost, rel=1e-12)
        # ... and the ruler agrees to the trapezoid rule's accuracy
        tol = ruler_tolerance(w, problem.rate_second_derivative_bound())
        assert abs(problem.path_static_cost(w) - plan.cost) <= tol
        for key in STAT_KEYS:
            assert key in plan.stats, key
    if np.isfinite(ref):
        assert plans["astar"].stats["expanded"] <= plans["dijkstra"].stats["expanded"]


@pytest.mark.parametrize("name,res_deg", [("two-link", 10.0), ("two-link", 7.0), ("thesis-lift", 20.0),
                                          ("heavy-lift", 20.0), ("shelf", 30.0)])
def test_shipped_scenarios_equal_scipy_on_dense_edges(name, res_deg):
    """The Lipschitz-certified edge set equals the dense motion_valid one, and the costs equal scipy's."""
    problem = load_scenario(name)
    delta = float(np.deg2rad(res_deg))
    fast = build_lattice(problem, delta)
    dense = build_lattice(problem, delta, edge_check="dense")
    assert fast.edge_check == "lipschitz"
    np.testing.assert_array_equal(fast.valid, dense.valid)
    np.testing.assert_array_equal(fast.edge_bits, dense.edge_bits)
    if problem.n == 3:  # the oracle's torques are ERRATA's 3-link closed form
        assert_lattice_edges_match_oracle(problem, fast, 25 if problem.obstacles else 100)
    ref = explicit_reference(problem, delta)
    d = get_planner("dijkstra", resolution_deg=res_deg).plan(problem)
    a = get_planner("astar", resolution_deg=res_deg).plan(problem)
    if not np.isfinite(ref):
        assert d.status is PlanStatus.FAILED and a.status is PlanStatus.FAILED
        return
    for plan in (d, a):
        assert plan.status is PlanStatus.EXACT
        assert plan.cost == pytest.approx(ref, rel=1e-9)
        assert problem.path_valid(plan.waypoints)
        tol = ruler_tolerance(plan.waypoints, arm_rate_second_derivative_bound(problem))
        assert abs(problem.path_static_cost(plan.waypoints) - plan.cost) <= tol
    assert a.stats["expanded"] <= d.stats["expanded"]


@pytest.mark.parametrize("name,res", [("heavy-lift", 9.0), pytest.param("shelf", 15.0, marks=pytest.mark.slow)])
def test_lipschitz_edges_equal_dense_with_torque_limits_active(name, res):
    """Finer lattices, where many edges need the certified check's subdivision (torque limits, the shelf's
    board): the same edges as checking every edge with it, and none the oracle rejects."""
    problem = load_scenario(name)
    fast = build_lattice(problem, float(np.deg2rad(res)))
    assert fast.stats["edges_dense_checked"] > 0  # the fallback was exercised
    dense = build_lattice(problem, float(np.deg2rad(res)), edge_check="dense")
    np.testing.assert_array_equal(fast.edge_bits, dense.edge_bits)
    assert_lattice_edges_match_oracle(problem, fast, 400 if name == "heavy-lift" else 150)


def test_region_evaluation_equals_full_build():
    problem = load_scenario("heavy-lift")
    delta = float(np.deg2rad(10))
    full = build_lattice(problem, delta)
    lazy = build_lattice(problem, delta, evaluate=False)
    rng = np.random.default_rng(0)
    order = rng.permutation(full.n_nodes)
    for part in np.array_split(order, 5):  # evaluate in random pieces
        lazy.evaluate(part)
    np.testing.assert_array_equal(lazy.edge_bits, full.edge_bits)
    np.testing.assert_array_equal(lazy.rate, full.rate)


# ----------------------------------------------------------------------------- A*


@pytest.mark.parametrize("seed", range(4))
def test_weighted_astar_within_weight_of_optimum(seed):
    problem = field_problem(50 + seed, 3, blocked=0.15)
    res = float(np.rad2deg(0.1))
    opt = get_planner("dijkstra", resolution_deg=res).plan(problem)
    assert opt.status is PlanStatus.EXACT
    prev = None
    for w in (1.0, 1.5, 3.0):
        plan = get_planner("astar", resolution_deg=res, weight=w).plan(problem)
        assert plan.status is PlanStatus.EXACT
        assert opt.cost * (1 - 1e-12) <= plan.cost <= w * opt.cost * (1 + 1e-12)
        assert problem.path_valid(plan.waypoints)
        if prev is not None:
            assert plan.stats["expanded"] <= prev.stats["expanded"] * 1.5  # weighting is meant to prune
        prev = plan


@pytest.mark.parametrize("name", ["two-link", "thesis-lift", "heavy-lift"])
def test_astar_prunes_and_matches_dijkstra(name):
    problem = load_scenario(name)
    res = 5.0 if name == "two-link" else 10.0
    d = get_planner("dijkstra", resolution_deg=res).plan(problem)
    a = get_planner("astar", resolution_deg=res).plan(problem)
    z = get_planner("astar", resolution_deg=res, heuristic="zero").plan(problem)
    assert a.cost == pytest.approx(d.cost, rel=1e-9)
    assert z.cost == pytest.approx(d.cost, rel=1e-12)
    assert z.stats["expanded"] == d.stats["expanded"]
    assert a.stats["expanded"] < d.stats["expanded"]  # the projection heuristic does prune
    assert 0 < a.stats["h_start"] <= a.cost


# ----------------------------------------------------------------------------- modified Dijkstra

SCENARIO_RES = {"two-link": 5.0, "thesis-lift": 10.0, "heavy-lift": 10.0, "shelf": 10.0}


@pytest.mark.parametrize("name", list_scenarios())
def test_modified_dijkstra_on_every_shipped_scenario(name):
    problem = load_scenario(name)
    res = SCENARIO_RES.get(name, 10.0)
    d = get_planner("dijkstra", resolution_deg=res).plan(problem)
    m = get_planner("modified_dijkstra", resolution_deg=res).plan(problem)
    assert d.status is PlanStatus.EXACT and m.status is PlanStatus.EXACT, m.message
    assert problem.path_valid(m.waypoints)
    assert m.stats["expanded"] < d.stats["expanded"]
    assert m.stats["stages"] >= 2 and m.stats["corridor_width"] >= 2
    assert sum(s["expanded"] for s in m.stats["stage_log"]) == m.stats["expanded"]
    # the corridor is a subgraph of the lattice: never below Dijkstra's cost, and Dijkstra's when
    # the last stage covered the whole lattice or the certificate holds
    assert m.cost >= d.cost * (1 - 1e-12)
    assert m.stats["optimality"] in ("certified", "unverified")
    if m.stats["whole_lattice"] or m.stats["optimality"] == "certified":
        assert m.cost == pytest.approx(d.cost, rel=1e-12)
    else:  # unverified means the lower bound on leaving the corridor is below the found cost
        assert m.stats["certificate_lower_bound"] < m.cost
    # plan.cost is the trapezoid sum over its own polyline (recomputed here from the cost rate)
    w = m.waypoints
    c = problem.static_cost_rate(w)
    assert m.cost == pytest.approx(float(np.sum(0.5 * (c[1:] + c[:-1]) * np.linalg.norm(np.diff(w, axis=0), axis=1))),
                                   rel=1e-9)
    assert m.stats["stage_log"][-1]["cost"] == pytest.approx(m.cost, rel=1e-12)
    # certify=true always reaches Dijkstra's cost (scipy's, by test_shipped_scenarios_equal_scipy_on_dense_edges)
    mc = get_planner("modified_dijkstra", resolution_deg=res, certify=True).plan(problem)
    assert mc.stats["optimality"] == "certified"
    assert mc.cost == pytest.approx(d.cost, rel=1e-12)


@pytest.mark.parametrize("name", ["two-link", "thesis-lift"])
def test_modified_dijkstra_at_the_default_resolution_small(name):
    """The defaults (5 deg, coarsen 4, corridor 2) on the two small scenarios, in the default suite."""
    problem = load_scenario(name)
    d = get_planner("dijkstra").plan(problem)
    m = get_planner("modified_dijkstra").plan(problem)
    assert m.status is PlanStatus.EXACT and problem.path_valid(m.waypoints)
    assert m.stats["expanded"] < d.stats["expanded"]
    assert m.cost >= d.cost * (1 - 1e-12)
    if m.stats["optimality"] == "certified":
        assert m.cost == pytest.approx(d.cost, rel=1e-12)


def random_cluttered_two_link(seed: int):
    from benchmarks.perf.optimality import random_cluttered_problem

    return random_cluttered_problem(seed, "two-link")


def test_modified_dijkstra_certify_equals_dijkstra_on_a_hundred_cluttered_problems():
    seen_unverified_suboptimal = 0
    solved = 0
    for seed in range(100):
        p = random_cluttered_two_link(seed)
        d = get_planner("dijkstra", resolution_deg=6).plan(p)
        m = get_planner("modified_dijkstra", resolution_deg=6, coarsen=3, corridor=1, max_widenings=0).plan(p)
        mc = get_planner("modified_dijkstra", resolution_deg=6, coarsen=3, corridor=1, max_widenings=0,
                         certify=True).plan(p)
        assert mc.solved == d.solved == m.solved or not d.solved
        if not d.solved:
            continue
        solved += 1
        assert mc.cost == pytest.approx(d.cost, rel=1e-12)
        assert mc.stats["optimality"] == "certified"
        if m.stats["optimality"] == "certified":  # soundness: a certified corridor is optimal
            assert m.cost == pytest.approx(d.cost, rel=1e-12)
        if m.cost > d.cost * (1 + 1e-9):
            assert m.stats["optimality"] == "unverified"
            seen_unverified_suboptimal += 1
    assert solved >= 50
    assert seen_unverified_suboptimal >= 1  # the case exists, and is reported unverified


def test_modified_dijkstra_with_a_whole_lattice_corridor_is_dijkstra():
    problem = load_scenario("thesis-lift")
    d = get_planner("dijkstra", resolution_deg=10).plan(problem)
    m = get_planner("modified_dijkstra", resolution_deg=10, corridor=1000).plan(problem)
    assert m.stats["whole_lattice"] is True
    assert m.cost == pytest.approx(d.cost, rel=1e-12)


def test_modified_dijkstra_widens_when_the_path_touches_the_wall():
    problem = load_scenario("heavy-lift")
    m = get_planner("modified_dijkstra", resolution_deg=5, corridor=1, max_widenings=5).plan(problem)
    log = m.stats["stage_log"]
    widths = [s["width"] for s in log if s["stage"] == "corridor"]
    assert widths == sorted(widths) and widths[0] == 1 and len(widths) >= 3
    for s, nxt in itertools.pairwise(log[1:]):
        assert s["touched_wall"] and nxt["width"] == min(2 * s["width"], max(m.stats["lattice_shape"]))
    assert m.stats["widenings"] == len(widths) - 1


# ----------------------------------------------------------------------------- statuses


PLANNERS = ("dijkstra", "astar", "modified_dijkstra")


@pytest.mark.parametrize("planner", PLANNERS)
def test_unreachable_goal_fails_with_a_reason(planner):
    problem = field_problem(3, 2, blocked=0.0)
    wall = problem.blocked.copy()
    wall[wall.shape[0] // 2, :] = True  # a wall of blocked nodes across the lattice
    problem = problem.replace(blocked=wall)
    plan = get_planner(planner, resolution_deg=float(np.rad2deg(0.1))).plan(problem)
    assert plan.status is PlanStatus.FAILED
    assert "not reachable" in plan.message
    assert plan.waypoints is None and not plan.solved


def _point_segment_distance(p, a, b):
    """Distance from point p to the segments a-b ((..., n) each), for the test doubles' notches."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0, 1)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def _notched(base, start, invalid_region):
    """A FieldProblem whose configurations in ``invalid_region(q)`` are invalid, also along motions
    (a motion is invalid when it meets the region: ``invalid_region`` takes the segment too)."""

    @dataclass
    class Notch(FieldProblem):
        def is_valid(self, q):
            q = np.asarray(q, dtype=float)
            return super().is_valid(q) & ~invalid_region(q, q)

        def motion_valid(self, qa, qb):
            return super().motion_valid(qa, qb) & ~invalid_region(qa, qb)

    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    return Notch(**{**fields, "start": start})


@pytest.mark.parametrize("planner", PLANNERS)
def test_blocked_nearest_connector_uses_another_neighbour(planner):
    """The segment from the start to its nearest node is blocked: another neighbour joins it."""
    base = field_problem(4, 2, blocked=0.0)
    delta = 0.1
    node = base.q_min + np.array([3, 3]) * delta
    start = node + np.array([0.04, -0.04])
    mid = 0.5 * (start + node)
    problem = _notched(base, start, lambda qa, qb: _point_segment_distance(mid, qa, qb) < 0.01)
    assert problem.is_valid(start) and not problem.motion_valid(start, node)
    plan = get_planner(planner, resolution_deg=float(np.rad2deg(delta))).plan(problem)
    assert plan.status is PlanStatus.EXACT, plan.message
    assert not np.allclose(plan.waypoints[1], node)  # it left through another node
    assert problem.path_valid(plan.waypoints)
    assert plan.cost == pytest.approx(explicit_reference(problem, delta), rel=1e-9)


@pytest.mark.parametrize("planner", PLANNERS)
def test_invalid_connector_fails(planner):
    """The start is valid but a ring around it blocks every straight segment out of it."""
    base = field_problem(4, 2, blocked=0.0)
    delta = 0.1
    start = base.q_min + np.array([3, 3]) * delta + np.array([0.04, -0.04])

    def ring(qa, qb):
        d_near = _point_segment_distance(start, qa, qb)
        d_far = np.maximum(np.linalg.norm(qa - start, axis=-1), np.linalg.norm(qb - start, axis=-1))
        return (d_near < 0.03) & (d_far > 0.01)

    problem = _notched(base, start, ring)
    assert problem.is_valid(start)
    plan = get_planner(planner, resolution_deg=float(np.rad2deg(delta))).plan(problem)
    assert plan.status is PlanStatus.FAILED
    assert "start" in plan.message and "certified valid motion" in plan.message
    assert np.isnan(explicit_reference(problem, delta))


@pytest.mark.parametrize("planner", PLANNERS)
def test_invalid_start_and_goal(planner):
    p = load_scenario("two-link")
    pl = get_planner(planner, resolution_deg=10)
    out = pl.plan(p.replace(start=np.deg2rad([-100.0, 0.0])))
    assert out.status is PlanStatus.INVALID_START and "outside" in out.message
    out = pl.plan(p.replace(start=np.zeros(2), tau_max=np.array([1.0, 1.0])))
    assert out.status is PlanStatus.INVALID_START and "over its limit" in out.message
    out = pl.plan(p.replace(goal=np.deg2rad([60.0, 170.0])))
    assert out.status is PlanStatus.INVALID_GOAL


@pytest.mark.parametrize("planner", PLANNERS)
def test_tiny_time_limit_on_a_big_lattice_times_out(planner):
    problem = load_scenario("thesis-lift")
    plan = get_planner(planner, resolution_deg=2.0).plan(problem, Budget(time_limit_s=0.003))
    assert plan.status is PlanStatus.TIMEOUT
    assert "time limit" in plan.message
    assert plan.waypoints is None


def test_expansion_cap_is_a_timeout_status():
    plan = get_planner("dijkstra", resolution_deg=10).plan(load_scenario("thesis-lift"),
                                                           Budget(max_iterations=100))
    assert plan.status is PlanStatus.TIMEOUT and "expansion limit" in plan.message
    assert plan.stats["expanded"] == 100


# ----------------------------------------------------------------------------- options, stats, CLI


def test_options_are_validated():
    with pytest.raises(PlannerOptionError, match="valid options"):
        get_planner("dijkstra", resolution=5)
    with pytest.raises(PlannerOptionError, match="connectivity"):
        get_planner("dijkstra", connectivity="diagonal")
    with pytest.raises(PlannerOptionError, match="resolution_deg"):
        get_planner("astar", resolution_deg=-1)
    with pytest.raises(PlannerOptionError, match="weight"):
        get_planner("astar", weight=0.5)
    with pytest.raises(PlannerOptionError, match="coarsen"):
        get_planner("modified_dijkstra", coarsen=1.5)
    assert get_planner("modified_dijkstra", coarsen=3.0).options.coarsen == 3


def test_axis_connectivity_costs_at_least_full():
    problem = load_scenario("two-link")
    full = get_planner("dijkstra", resolution_deg=5).plan(problem)
    axis = get_planner("dijkstra", resolution_deg=5, connectivity="axis").plan(problem)
    assert axis.status is PlanStatus.EXACT
    assert axis.cost >= full.cost
    steps = np.abs(np.diff(axis.waypoints[1:-1], axis=0)) > 1e-9
    assert np.all(steps.sum(axis=1) == 1)  # one joint at a time
    assert explicit_reference(problem, float(np.deg2rad(5)), "axis") == pytest.approx(axis.cost, rel=1e-9)


def test_stats_are_complete_and_consistent():
    problem = load_scenario("thesis-lift")
    plan = get_planner("dijkstra", resolution_deg=10).plan(problem)
    st = plan.stats
    for key in STAT_KEYS:
        assert key in st
    assert st["lattice_nodes"] == int(np.prod(st["lattice_shape"])) == 19 * 31 * 31
    assert 0 < st["valid_fraction"] <= 1
    # 21 bytes of per-node arrays (+1 for the goal mask of several goal nodes), and a heap of (key, node)
    # pairs that grows with OPEN (12 bytes an entry)
    assert 21 * st["lattice_nodes"] < st["search_bytes"] <= 35 * st["lattice_nodes"]
    assert st["generated"] >= st["expanded"] - 1
    json.dumps(plan.to_dict())  # everything is serialisable


def test_cli_plan_json_in_a_subprocess():
    out = subprocess.run([sys.executable, "-m", "benchmarks.cli", "plan", "two-link", "--planner", "dijkstra",
                          "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["status"] == "exact" and data["planner"] == "dijkstra"
    w = np.array(data["waypoints"])
    assert w.ndim == 2 and w.shape[1] == 2
    np.testing.assert_allclose(w[0], np.deg2rad([-90, 0]))
    assert data["cost"] > 0 and data["stats"]["expanded"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", list_scenarios())
def test_modified_dijkstra_at_the_default_resolution(name):
    """The defaults (5 deg, coarsen 4, corridor 2): valid, fewer expansions, never below dijkstra."""
    problem = load_scenario(name)
    d = get_planner("dijkstra").plan(problem)
    m = get_planner("modified_dijkstra").plan(problem)
    a = get_planner("astar").plan(problem)
    assert m.status is PlanStatus.EXACT and problem.path_valid(m.waypoints)
    assert m.stats["expanded"] < d.stats["expanded"]
    assert m.cost >= d.cost * (1 - 1e-12)
    assert a.cost == pytest.approx(d.cost, rel=1e-9)
    assert a.stats["expanded"] <= d.stats["expanded"]

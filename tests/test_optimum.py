"""Path optimality against closed-form and independent oracles: fast marching, the extended stencil, the estimate."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from dynamics.arm import PlanarArm
from planners.base import PlanStatus, get_planner
from planners.grid.exact_edges import edge_costs_of, node_edge_costs_of
from planners.grid.fast_marching import value_function
from planners.grid.grid_planners import projection_blocks, relaxation_heuristic
from planners.grid.lattice import build_lattice, direction_steps
from planners.problem import Problem
from planners.problem.obstacles import Circle

D2R = np.pi / 180


def constant_rate_problem(c: float = 3.0, goal_deg=(40.0, 20.0)) -> Problem:
    """No gravity: c(q) = length_weight everywhere, so the optimum is c x the straight joint distance."""
    arm = PlanarArm([0.5, 0.4], [1.0, 1.0], gravity=0.0)
    return Problem(arm=arm, q_min=np.deg2rad([-90, -90]), q_max=np.deg2rad([90, 90]), tau_max=np.array([1.0, 1.0]),
                   start=np.zeros(2), goal=np.deg2rad(goal_deg), length_weight=c, name="constant-rate")


def one_link_problem() -> Problem:
    arm = PlanarArm([0.6], [2.0], payload=1.0)
    return Problem(arm=arm, q_min=np.deg2rad([-90]), q_max=np.deg2rad([90]), tau_max=np.array([100.0]),
                   start=np.deg2rad([-80.0]), goal=np.deg2rad([70.0]), name="one-link")


def arc_integral(p: Problem) -> float:
    """The one-link optimum: the arc itself, integral of c(q) dq by scipy quad."""
    val, _err = quad(lambda q: float(p.static_cost_rate(np.array([q]))), p.start[0], p.goal[0], epsabs=1e-12)
    return val


# ----------------------------------------------------------------------------- closed-form optima


def test_constant_rate_lattice_full_is_off_by_its_distortion_extended_is_exact():
    p = constant_rate_problem()
    c = p.length_weight
    h = 5 * D2R
    opt = c * np.linalg.norm(p.goal - p.start)
    full = get_planner("dijkstra", resolution_deg=5, connectivity="full").plan(p)
    ext = get_planner("dijkstra", resolution_deg=5, connectivity="extended").plan(p)
    # the goal is 8 x 4 cells away: full needs 4 diagonal + 4 axis moves, extended 4 moves (2, 1)
    assert full.cost == pytest.approx(c * (4 * math.sqrt(2) + 4) * h, rel=1e-12)
    assert full.cost / opt == pytest.approx((math.sqrt(2) + 1) / math.sqrt(5), rel=1e-12)
    assert ext.cost == pytest.approx(opt, rel=1e-12)


def test_constant_rate_fast_marching_within_one_cell_and_converging():
    p = constant_rate_problem()
    c = p.length_weight
    opt = c * np.linalg.norm(p.goal - p.start)
    errs = []
    for res in (4.0, 2.0, 1.0):
        plan = get_planner("fast_marching", resolution_deg=res).plan(p)
        assert plan.status is PlanStatus.EXACT and p.path_valid(plan.waypoints)
        assert np.allclose(plan.waypoints[0], p.start) and np.allclose(plan.waypoints[-1], p.goal)
        J = p.path_static_cost_exact(plan.waypoints)
        h = res * D2R
        u = plan.stats["u_start"]
        assert J >= opt * (1 - 1e-12)  # nothing beats the straight line
        # O(h): the value within one cell's cost of the optimum, the path's cost too
        assert abs(u - opt) <= c * h
        assert J - opt <= c * h
        errs.append(abs(u - opt))
    assert errs[1] < errs[0] and errs[2] < errs[1]


def test_one_link_optimum_is_the_arc_integral():
    p = one_link_problem()
    opt = arc_integral(p)
    L = p.goal[0] - p.start[0]
    k = abs(p.arm.gravity_coefficients()[0])
    c2 = 2 * k * k  # |d^2/dq^2 (k cos q)^2| = |2 k^2 cos 2q| <= 2 k^2
    for res in (5.0, 2.0):
        h = res * D2R
        fm = get_planner("fast_marching", resolution_deg=res).plan(p)
        assert fm.status is PlanStatus.EXACT
        # the path is the arc: its exact cost is the integral
        assert p.path_static_cost_exact(fm.waypoints) == pytest.approx(opt, rel=1e-9)
        assert abs(fm.stats["u_start"] - opt) <= max(p.static_cost_rate(np.array([[0.0]]))[0], 1.0) * 2 * h
        full = get_planner("dijkstra", resolution_deg=res).plan(p)
        # trapezoid rule on the arc (plus the two connectors): error <= h^2 / 12 max|c''| L
        assert abs(full.cost - opt) <= h * h / 12 * c2 * L + 1e-9
        ext = get_planner("dijkstra", resolution_deg=res, connectivity="extended").plan(p)
        assert ext.cost == pytest.approx(opt, rel=1e-9)  # exact closed form per edge


# ----------------------------------------------------------------------------- fast marching


def test_fast_marching_value_agrees_with_its_own_path_and_converges_on_a_smooth_problem():
    """two-link without torque limits: u smooth except at the source.

    Bound: the path's exact cost J is at least the optimum u*, and the value's error is the
    difference of two consecutive levels times 1 / (1 - 2^-p) with the observed order p >= 1
    (u_h - u* ~ C h^p); so |u_h - J| <= |u_h - u*| + |J - u*| <= 2 |u_h - u_{h/2}| / (1 - 2^-1) + (J - u_h/4-ish).
    We check the simpler consequences: J <= u_h + |u_h - u_{h/2}| * 2 and u_h >= J - 2 |u_h - u_{h/2}|.
    """
    from benchmarks.scenarios import load_scenario

    p = load_scenario("two-link")
    p = p.replace(tau_max=np.array([1e4, 1e4]))
    vals, Js = [], []
    for res in (6.0, 3.0, 1.5):
        plan = get_planner("fast_marching", resolution_deg=res).plan(p)
        assert plan.status is PlanStatus.EXACT and p.path_valid(plan.waypoints)
        vals.append(plan.stats["u_start"])
        Js.append(p.path_static_cost_exact(plan.waypoints))
    for i in range(2):
        step = abs(vals[i] - vals[i + 1])
        assert abs(vals[i + 1] - Js[i + 1]) <= 2 * step + 1e-9
    # halving the spacing reduces the error at the observed order (>= 1): differences shrink by >= 2
    d1, d2 = vals[0] - vals[1], vals[1] - vals[2]
    assert d1 > 0 and d2 > 0 and d1 / d2 >= 2.0


def walled_problem(lo_deg: float, hi_deg: float) -> Problem:
    """The constant-rate problem with a wall lo < q1 < hi (degrees) between start and goal: not connected."""

    class Wall(Problem):
        def is_valid(self, q):
            q = np.asarray(q, float)
            return self.in_bounds(q) & ~((q[..., 0] > lo_deg * D2R) & (q[..., 0] < hi_deg * D2R))

    base = constant_rate_problem()
    return Wall(**{f: getattr(base, f) for f in ("arm", "q_min", "q_max", "tau_max", "start", "goal",
                                                 "length_weight")})


def test_fast_marching_disconnected_start_and_goal_fail_with_the_reason():
    p = walled_problem(10, 20)
    plan = get_planner("fast_marching", resolution_deg=3).plan(p)
    assert plan.status is PlanStatus.FAILED and "not connected" in plan.message
    d = get_planner("dijkstra", resolution_deg=3).plan(p)
    assert d.status is PlanStatus.FAILED and "not reachable" in d.message


def test_a_grid_too_large_is_refused_before_allocating():
    from benchmarks.scenarios import load_scenario

    p = load_scenario("thesis-lift")
    tracemalloc.start()
    for planner in ("fast_marching", "dijkstra"):
        with pytest.raises(ValueError, match=r"GiB.*limit") as exc:
            value_function(p, 0.05 * D2R) if planner == "fast_marching" else build_lattice(p, 0.05 * D2R)
        assert "coarser resolution" in str(exc.value)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 50e6  # nothing near the grid's size was allocated
    plan = get_planner("fast_marching", resolution_deg=0.05).plan  # the planner raises the same clear error
    with pytest.raises(ValueError, match="limit"):
        plan(p)


def test_fast_marching_options_are_validated():
    from planners.base import PlannerOptionError

    for bad in ({"order": 3}, {"resolution_deg": 0}, {"step_fraction": 2}):
        with pytest.raises(PlannerOptionError):
            get_planner("fast_marching", **bad)


# ----------------------------------------------------------------------------- the extended stencil


def cluttered(n: int = 3) -> Problem:
    from benchmarks.scenarios import load_scenario

    p = load_scenario("two-link" if n == 2 else "thesis-lift")
    first = (0.5, -0.6) if n == 2 else (0.45, -0.35)  # two-link: a disc its optimal path must go around
    return p.replace(obstacles=(Circle(center_m=first, radius_m=0.1 if n == 2 else 0.12),
                                Circle(center_m=(-0.3, 0.5), radius_m=0.1)), link_radius_m=0.02)


def test_extended_stencil_has_the_primitive_moves():
    for n, count in ((2, 16), (3, 98)):
        st = direction_steps(n, "extended")
        assert len(st) == count and len({tuple(s) for s in st}) == count
        assert np.all(np.abs(st) <= 2) and np.all(np.gcd.reduce(np.abs(st), axis=1) == 1)
        assert np.array_equal(st[::-1], -st)  # D - 1 - d is the negation of d


@pytest.mark.parametrize("n", [2, 3])
def test_extended_edges_cost_the_closed_form_and_a_dense_trapezoid(n):
    p = cluttered(n).replace(obstacles=())  # the cost does not depend on obstacles; their edge checks are slow
    lat = build_lattice(p, (10.0 if n == 3 else 5.0) * D2R, "extended")
    bits = np.unpackbits(lat.edge_bits, axis=1, bitorder="little")[:, :len(lat.steps)]
    vs, ds = np.nonzero(bits)
    pick = np.random.default_rng(1).choice(len(vs), size=min(400, len(vs)), replace=False)
    vs, ds = vs[pick], ds[pick]
    qa = lat.config(vs)
    qb = qa + lat.steps[ds] * lat.resolution_rad
    kernel = edge_costs_of(lat.graph().exact, vs.astype(np.int64), ds.astype(np.int64))
    assert np.allclose(kernel, p.segment_static_cost_exact(qa, qb), rtol=1e-10, atol=1e-9)
    # the search's all-directions-at-once costs: the per-edge formula bit for bit
    batched = np.array([node_edge_costs_of(lat.graph().exact, int(v))[d] for v, d in zip(vs, ds, strict=True)])
    assert np.array_equal(batched, kernel)
    hs = 0.01 * D2R
    dense = p.replace(cost_step_rad=hs).segment_static_cost(qa, qb)
    # trapezoid error <= hs^2 / 12 max|c''| L; along a unit-speed line |phi_j'| <= sqrt(j + 1), so with
    # K_i = sum_{j>=i} |k_j|, S_i = sum |k_j| sqrt(j + 1), R_i = sum |k_j| (j + 1):
    # |c''| = |sum_i w_i^2 2 (tau_i'^2 + tau_i tau_i'')| <= 2 sum_i w_i^2 (S_i^2 + K_i R_i)
    k = np.abs(p.arm.gravity_coefficients())
    j = np.arange(n)
    K = np.array([k[i:].sum() for i in range(n)])
    S = np.array([(k[i:] * np.sqrt(j[i:] + 1)).sum() for i in range(n)])
    R = np.array([(k[i:] * (j[i:] + 1)).sum() for i in range(n)])
    c2 = 2 * np.sum(p.torque_weight ** 2 * (S ** 2 + K * R))
    L = np.linalg.norm(qb - qa, axis=1)
    assert np.all(np.abs(kernel - dense) <= hs * hs / 12 * c2 * L + 1e-12)


@pytest.mark.parametrize("n", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_extended_edge_validity_equals_an_independent_dense_check(n):
    """Every edge (2-D) or 1500 random (node, direction) pairs (3-D) against is_valid sampled every 0.1 deg."""
    p = cluttered(n)
    res = (30.0 if n == 3 else 6.0) * D2R
    lip = build_lattice(p, res, "extended", edge_check="lipschitz")
    fine = p.replace(motion_resolution_rad=0.1 * D2R)
    N, D = lip.n_nodes, len(lip.steps)
    shape = np.asarray(lip.shape)
    if n == 2:
        vv, dd = np.meshgrid(np.arange(N), np.arange(D), indexing="ij")
        vv, dd = vv.ravel(), dd.ravel()
    else:
        rng = np.random.default_rng(3)
        vv, dd = rng.integers(0, N, 1500), rng.integers(0, D, 1500)
    nb = lip.coords(vv) + lip.steps[dd]
    inside = np.all((nb >= 0) & (nb < shape), axis=1)
    expect = np.zeros(len(vv), bool)
    for d in np.unique(dd[inside]):  # batched per direction: one length, one sampling
        sel = np.flatnonzero(inside & (dd == d))
        qa = lip.config(vv[sel])
        expect[sel] = fine.motion_valid(qa, qa + lip.steps[d] * res)
    bits = np.unpackbits(lip.edge_bits, axis=1, bitorder="little")[:, :D].astype(bool)
    assert np.array_equal(bits[vv, dd], expect)
    assert expect.any() and not expect.all()


SMALL_EXTENDED = [(2, True, 5.0), (3, False, 10.0)]  # (joints, obstacles, deg): 3-D edge checks near discs are slow


def small_extended(n: int, obstacles: bool) -> Problem:
    p = cluttered(n)
    return p if obstacles else p.replace(obstacles=())


@pytest.mark.parametrize(("n", "obstacles", "res"), SMALL_EXTENDED)
def test_dijkstra_extended_equals_scipy_on_the_identical_graph(n, obstacles, res):
    p = small_extended(n, obstacles)
    lat = build_lattice(p, res * D2R, "extended")
    plan = get_planner("dijkstra", resolution_deg=res, connectivity="extended").plan(p)
    bits = np.unpackbits(lat.edge_bits, axis=1, bitorder="little")[:, :len(lat.steps)]
    vs, ds = np.nonzero(bits)
    us = vs + lat.dir_offset[ds]
    qa = lat.config(vs)
    w = p.segment_static_cost_exact(qa, qa + lat.steps[ds] * lat.resolution_rad)
    A = csr_matrix((np.maximum(w, 1e-300), (vs, us)), shape=(lat.n_nodes, lat.n_nodes))
    s0 = lat.nearest_valid(p.start)
    g0 = lat.nearest_valid(p.goal)
    ref = sp_dijkstra(A, directed=True, indices=s0)[g0]
    conn = p.segment_static_cost_exact(np.stack([p.start, p.goal]), np.stack([lat.config(s0), lat.config(g0)]))
    assert plan.status is PlanStatus.EXACT
    assert plan.cost == pytest.approx(ref + conn.sum(), rel=1e-9)
    assert p.path_static_cost_exact(plan.waypoints) == pytest.approx(plan.cost, rel=1e-9)


@pytest.mark.parametrize(("n", "obstacles", "res"), SMALL_EXTENDED)
def test_extended_projection_heuristic_is_admissible_and_consistent(n, obstacles, res):
    p = small_extended(n, obstacles)
    lat = build_lattice(p, res * D2R, "extended")
    g0 = lat.nearest_valid(p.goal)
    h, _ = relaxation_heuristic(lat, g0, projection_blocks(lat.shape))
    bits = np.unpackbits(lat.edge_bits, axis=1, bitorder="little")[:, :len(lat.steps)]
    vs, ds = np.nonzero(bits)
    us = vs + lat.dir_offset[ds]
    qa = lat.config(vs)
    w = p.segment_static_cost_exact(qa, qa + lat.steps[ds] * lat.resolution_rad)
    fin = np.isfinite(h[us])
    assert np.all(h[vs][fin] <= w[fin] + h[us][fin] + 1e-9 * (1 + h[vs][fin]))  # consistent
    A = csr_matrix((np.maximum(w, 1e-300), (vs, us)), shape=(lat.n_nodes, lat.n_nodes))
    to_goal = sp_dijkstra(A.T.tocsr(), directed=True, indices=g0)
    ok = np.isfinite(to_goal)
    assert np.all(h[ok] <= to_goal[ok] * (1 + 1e-9) + 1e-9)  # admissible
    assert h[g0] == 0
    d = get_planner("dijkstra", resolution_deg=res, connectivity="extended").plan(p)
    a = get_planner("astar", resolution_deg=res, connectivity="extended").plan(p)
    assert a.cost == pytest.approx(d.cost, rel=1e-9) and a.stats["expanded"] <= d.stats["expanded"]


def test_extended_rejects_a_problem_with_its_own_cost_rate():
    class Own(Problem):
        def static_cost_rate(self, q):
            return np.ones(np.shape(q)[:-1])

    base = constant_rate_problem()
    p = Own(**{f: getattr(base, f) for f in ("arm", "q_min", "q_max", "tau_max", "start", "goal")})
    with pytest.raises(ValueError, match="closed form"):
        build_lattice(p, 10 * D2R, "extended")


# ----------------------------------------------------------------------------- the reference optimum


def test_richardson_recovers_a_known_limit_and_order():
    from benchmarks.optimum import richardson

    u = [10.0 + 3.0 * h ** 2 for h in (4.0, 2.0, 1.0)]
    est, bar, p, note = richardson(u, 2.0)
    assert est == pytest.approx(10.0, rel=1e-12) and p == pytest.approx(2.0, rel=1e-12) and not note
    assert bar == pytest.approx(1.25 * 9.0 / 3.0, rel=1e-12)
    est, bar, p, note = richardson([1.0, 2.0, 1.5], 2.0)
    assert math.isnan(p) and est == 1.5 and note


def test_optimum_estimate_on_the_constant_rate_problem():
    """Fast marching's family alone converges slowly (a point source: error ~ h log h): its band need not
    hold the optimum, but the verified paths bound it from above and the bar widens to them."""
    from benchmarks.optimum import estimate_optimum

    p = constant_rate_problem()
    opt = p.length_weight * np.linalg.norm(p.goal - p.start)
    e = estimate_optimum(p, (4.0, 2.0, 1.0), polish=False)
    assert e.method == "fast_marching"
    assert e.best_path_cost >= opt * (1 - 1e-12)
    assert e.estimate - e.error_bar <= e.best_path_cost
    assert abs(e.estimate - opt) / opt < 0.01


# independent continuous optima (a polyline of 400 waypoints, exact Gauss-Legendre segment integrals,
# L-BFGS-B with the torque limits as penalties, several starts; from issue 12)
INDEPENDENT_OPTIMA = {"two-link": 1265.85, "thesis-lift": 5309.4, "heavy-lift": 17280.4}


@pytest.mark.parametrize("name", ["two-link", pytest.param("thesis-lift", marks=pytest.mark.slow),
                                  pytest.param("heavy-lift", marks=pytest.mark.slow)])
def test_optimum_estimate_holds_the_independent_optimum(name):
    from benchmarks.optimum import estimate_optimum
    from benchmarks.scenarios import load_scenario

    pytest.importorskip("casadi")
    p = load_scenario(name)
    e = estimate_optimum(p)
    ref = INDEPENDENT_OPTIMA[name]
    assert e.method == "collocation"
    assert abs(e.estimate - ref) <= e.error_bar + 0.01  # the reference is given to 0.01
    assert e.error_bar_rel < 0.005
    assert e.best_path_cost >= ref - 0.01  # a verified path never beats the optimum


def test_cli_optimum_json_and_figure(tmp_path, capsys):
    import json

    from benchmarks.cli import main

    fig = tmp_path / "fig.png"
    code = main(["optimum", "two-link", "--json", "--no-polish", "--resolutions", "12,6,3",
                 "--plot", str(fig), "--plot-resolutions", "15,10"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and fig.stat().st_size > 1000
    assert out["method"] == "fast_marching" and len(out["fmm_values"]) == 3
    assert set(out["figure"]["series"]) == {"dijkstra full", "dijkstra extended", "fast_marching"}
    # the figure's lattice values are the planners' own (exact cost of their paths)
    assert out["figure"]["series"]["dijkstra extended"][1] <= out["figure"]["series"]["dijkstra full"][1]
    assert main(["optimum", "two-link", "--resolutions", "3,2,1"]) == 2  # not a constant ratio: a clear error
    assert "constant ratio" in capsys.readouterr().err

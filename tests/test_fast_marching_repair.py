"""fast_marching's compiled descent, its local repair of corner cuts, its checked relaxation and its narrow band.

Oracles: closed forms (the gradient of a distance field; a constant rate's straight-line
optimum), the certified motion check and the dense trapezoid ruler of :class:`Problem` (not
the planner's code), the full-grid run of scikit-fmm, and for shelf the best verified path
found by an independent optimiser (below) and a lattice search.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.scenarios import load_scenario
from dynamics.arm import PlanarArm
from planners.base import PlannerOptionError, PlanStatus, get_planner
from planners.grid import fast_marching as fm
from planners.grid.fmm_descent import interp_direction
from planners.grid.path_repair import relax_path, repair_path
from planners.problem import Problem
from planners.problem.obstacles import Circle

D2R = np.pi / 180
# shelf: the best verified path of benchmarks.optimum.estimate_optimum (collocation, static mode, N = 100,
# Ipopt, an optimiser independent of the fast marching grid; its exact cost, certified valid), measured on
# main before this planner repaired its corner cuts (the estimate's own extrapolation: 6308.33 +- 1.04)
SHELF_COLLOCATION_PATH_COST = 6309.164803581729


def test_shelf_corner_cut_is_repaired_not_replaced_and_within_one_percent():
    p = load_scenario("shelf")
    raw = fm.value_function(p, 2 * D2R)
    path, why = fm.descend(p, raw, 0.5)
    assert why == "" and not p.path_valid(path)  # the case itself: the raw gradient path cuts a corner
    plan = get_planner("fast_marching", resolution_deg=2).plan(p)
    assert plan.status is PlanStatus.EXACT and plan.stats["descent"] == "gradient"
    assert plan.stats["repair_pushed"] > 0
    w = plan.waypoints
    assert np.array_equal(w[0], p.start) and np.array_equal(w[-1], p.goal)
    assert p.path_valid(w)  # the certified check, segment by segment
    J = p.path_static_cost_exact(w)
    assert plan.cost == pytest.approx(J, rel=1e-12)
    assert p.path_static_cost(w) == pytest.approx(J, rel=1e-4)  # the dense trapezoid ruler agrees
    # within 1 % of the independent optimiser's verified path (the node-descent fallback was +20 %)
    assert J <= 1.01 * SHELF_COLLOCATION_PATH_COST
    assert J >= 0.99 * SHELF_COLLOCATION_PATH_COST


@pytest.mark.slow
def test_shelf_fast_marching_beats_the_extended_lattice_at_the_same_spacing():
    """dijkstra extended (98 moves, exact edge costs) at 2 deg: a dense lattice optimum, above the continuous one."""
    p = load_scenario("shelf")
    ext = get_planner("dijkstra", resolution_deg=2, connectivity="extended").plan(p)
    plan = get_planner("fast_marching", resolution_deg=2).plan(p)
    assert ext.solved and plan.status is PlanStatus.EXACT and p.path_valid(plan.waypoints)
    assert p.path_static_cost_exact(plan.waypoints) < p.path_static_cost_exact(ext.waypoints)


def _graze_problem() -> Problem:
    """Two links, no torque limits to speak of, a disc the arm's tip grazes 6 mm deep at q1 = -10 deg, q2 = 60 deg.

    (The elbow bent, not stretched: at q2 = 0 the tip's reach is stationary in q2, a singular pose.)
    """
    arm = PlanarArm([0.5, 0.4], [1.0, 1.0])
    tip = 0.5 + 0.4 * np.exp(1j * np.deg2rad(60.0))
    r, a = 0.05, np.angle(tip) + np.deg2rad(-10.0)
    c = (abs(tip) + 0.01 + r - 0.006) * np.array([np.cos(a), np.sin(a)])
    return Problem(arm=arm, q_min=np.deg2rad([-180, -170]), q_max=np.deg2rad([180, 170]),
                   tau_max=np.array([1e4, 1e4]), start=np.deg2rad([-60.0, 60.0]), goal=np.deg2rad([60.0, 60.0]),
                   obstacles=(Circle(center_m=tuple(c), radius_m=r),), link_radius_m=0.01, name="graze")


def test_repair_pushes_a_corner_cut_out_and_only_locally():
    p = _graze_problem()
    s = np.linspace(0.0, 1.0, 121)[:, None]
    path = p.start + s * (p.goal - p.start)  # the stretched arm's tip cuts into the disc
    assert not p.path_valid(path)
    ok_before = np.asarray(p.is_valid(path))
    rep = repair_path(p, path)
    assert rep.path is not None and rep.message == ""
    assert p.path_valid(rep.path)  # the certified check
    assert np.array_equal(rep.path[0], p.start) and np.array_equal(rep.path[-1], p.goal)
    # points far from the box are untouched: the original ones whose both segments were valid stay put
    seg_ok = np.asarray(p.motion_valid(path[:-1], path[1:]))
    keep = np.r_[True, seg_ok[1:] & seg_ok[:-1], True] & ok_before
    kept = [i for i in range(len(path)) if keep[i]]
    assert all(np.any(np.all(rep.path == path[i], axis=1)) for i in kept)
    # and what moved moved little: every repaired point within 5 deg of the original polyline
    d = [np.min(np.linalg.norm(path - q, axis=1)) for q in rep.path]
    assert max(d) < 5 * D2R
    assert p.path_static_cost_exact(rep.path) < 1.05 * p.path_static_cost_exact(path)


def test_repair_gives_up_with_a_reason_when_the_valid_set_is_cut():
    """Joint 1 cannot hold a heavy first link near horizontal whatever joint 2 does: no path exists."""
    arm = PlanarArm([0.5, 0.4], [10.0, 1.0])  # |tau_1| >= k_1 - |k_2| ~ 27.5 N·m at q1 = 0
    p = Problem(arm=arm, q_min=np.deg2rad([-90, -170]), q_max=np.deg2rad([90, 170]), tau_max=np.array([20.0, 1e3]),
                start=np.deg2rad([-80.0, 0.0]), goal=np.deg2rad([80.0, 0.0]))
    path = p.start + np.linspace(0, 1, 31)[:, None] * (p.goal - p.start)
    assert p.is_valid(p.start) and p.is_valid(p.goal) and not p.path_valid(path)
    rep = repair_path(p, path, max_rounds=3)
    assert rep.path is None and "still invalid" in rep.message


def test_relax_lowers_the_cost_towards_the_straight_line_and_stays_valid():
    """Constant rate c: the optimum is c x the straight distance (closed form), and every polyline costs more."""
    arm = PlanarArm([0.5, 0.4], [1.0, 1.0], gravity=0.0)
    p = Problem(arm=arm, q_min=np.deg2rad([-90, -90]), q_max=np.deg2rad([90, 90]), tau_max=np.array([1.0, 1.0]),
                start=np.zeros(2), goal=np.deg2rad([40.0, 20.0]), length_weight=3.0)
    opt = 3.0 * np.linalg.norm(p.goal - p.start)
    s = np.linspace(0, 1, 41)
    zig = p.start + s[:, None] * (p.goal - p.start)
    zig[1:-1:2] += np.deg2rad([1.0, -2.0])
    J0 = p.path_static_cost_exact(zig)
    out, moves = relax_path(p, zig, 0.25 * D2R, rounds=40)
    J1 = p.path_static_cost_exact(out)
    assert moves > 0 and p.path_valid(out)
    assert opt * (1 - 1e-12) <= J1 < J0
    assert (J1 - opt) < 0.1 * (J0 - opt)  # most of the excess is gone
    assert np.array_equal(out[0], p.start) and np.array_equal(out[-1], p.goal)


def _elastic_band_every_point(problem, path, step, rounds):
    """The relaxation's documented rule, written plainly: every interior point of a parity tries every
    round (no skipped points), its moves checked one by one in Python (segment costs in closed form)."""
    from planners.grid.path_repair import FD_STEP_RAD
    from planners.problem.static_cost import pair_weights, segment_cost_py

    P = np.array(path, dtype=float)
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    pw = pair_weights(problem.arm.gravity_coefficients(), problem.torque_weight)
    lw = float(problem.length_weight)

    def two(a, x, b):
        return segment_cost_py(pw, lw, np.concatenate([a, x])) + segment_cost_py(pw, lw, np.concatenate([x, b]))

    kept = 0
    for _ in range(rounds):
        moved = 0
        for parity in (0, 1):
            moves = {}
            for i in range(1, len(P) - 1):
                if i % 2 != parity:
                    continue
                a, x, b = P[i - 1], P[i], P[i + 1]
                c0 = two(a, x, b)
                g = np.array([(two(a, x + FD_STEP_RAD * e, b) - c0) / FD_STEP_RAD for e in np.eye(len(x))])
                gn = math.sqrt(sum(gi * gi for gi in g))
                if gn == 0:
                    continue
                for s in (step, step / 4, step / 16):
                    y = np.minimum(np.maximum(x - s * g / gn, lo), hi)
                    if two(a, y, b) < c0 and problem.motion_valid(a, y) and problem.motion_valid(y, b):
                        moves[i] = y
                        break
            for i, y in moves.items():
                P[i] = y
            moved += len(moves)
        kept += moved
        if moved == 0:
            break
    return P, kept


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("name", ["two-link", "thesis-lift", "shelf"])
def test_relax_skipping_settled_points_equals_trying_every_point(name, compiled):
    """relax_path tries a point again only once it or a neighbour moved; the plain rule tries all, every round.
    Both of its forms: the rounds in one compiled loop (the stock check) and batched through motion_valid."""
    p = load_scenario(name)
    path = get_planner("fast_marching", resolution_deg=10, relax_rounds=0).plan(p).waypoints
    step = 0.125 * 10 * D2R
    out, kept = relax_path(p, path, step, rounds=6, compiled=compiled)
    ref, ref_kept = _elastic_band_every_point(p, path, step, 6)
    assert kept == ref_kept and kept > len(path)  # points keep moving for several rounds
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
    assert p.path_valid(out)  # every kept move is two certified segments: the certified path stays so


def test_compiled_descent_direction_points_down_a_distance_field():
    """u = |q - g| sampled on a grid: the interpolated direction is -(q - g) / |q - g| within O(h / |q - g|)."""
    h = 0.05
    shape = np.array([41, 37], dtype=np.int64)
    g = np.array([0.7, 0.9])
    k = np.indices(tuple(shape)).reshape(2, -1).T * h
    u = np.linalg.norm(k - g, axis=1)
    valid = np.ones(u.size, dtype=np.bool_)
    strides = np.array([shape[1], 1], dtype=np.int64)
    rng = np.random.default_rng(3)
    ws = [np.empty(2, np.int64), np.empty(2), np.empty(2, np.int64), np.empty(2), np.empty(2)]
    hits = np.zeros(1, dtype=np.int64)
    for _ in range(50):
        q = rng.uniform([0.1, 0.1], (shape - 2) * h)
        r = np.linalg.norm(q - g)
        if r < 6 * h:
            continue
        out = np.empty(2)
        assert interp_direction(u, valid, shape, strides, np.zeros(2), h, q, *ws, out, hits)
        assert np.linalg.norm(out) == pytest.approx(1.0, rel=1e-12)
        assert np.dot(out, -(q - g) / r) >= math.cos(3 * h / r)
    assert hits[0] == 0


def test_narrow_band_changes_nothing_below_it_and_the_planner_reruns_when_it_cuts_too_close(monkeypatch):
    p = load_scenario("thesis-lift")
    h = 4 * D2R  # 46 x 76 x 76 nodes: above BAND_MIN_NODES, so the band is used
    full = fm.value_function(p, h)
    B = 0.8 * full.value(p.start)
    band = fm.value_function(p, h, narrow=B)
    fin = np.isfinite(band.u)
    assert 0 < fin.sum() < np.isfinite(full.u).sum()
    assert np.array_equal(band.u[fin], full.u[fin]) and np.all(full.u[fin] <= B)
    assert np.all(full.u[~fin & np.isfinite(full.u)] >= B)  # what it cut lies above the bound
    ref = get_planner("fast_marching", resolution_deg=4, narrow_band=False).plan(p)
    banded = get_planner("fast_marching", resolution_deg=4, search_direction="forward").plan(p)
    assert banded.stats["narrow_band"] > 0 and "narrow_band_rerun" not in banded.stats
    assert banded.stats["narrow_band"] >= banded.stats["u_start"]
    assert banded.stats["u_start"] == ref.stats["u_start"]
    assert np.array_equal(banded.waypoints, ref.waypoints)
    # scikit-fmm's band: a valid coarse path's cost; with a factor that cannot hold the start, the rerun
    sk = get_planner("fast_marching", resolution_deg=4, engine="scikit-fmm").plan(p)
    assert sk.stats["narrow_band"] >= sk.stats["u_start"] and "narrow_band_rerun" not in sk.stats
    assert sk.stats["u_start"] == ref.stats["u_start"] and np.array_equal(sk.waypoints, ref.waypoints)
    monkeypatch.setattr(fm, "BAND_FACTOR", 0.5)
    rerun = get_planner("fast_marching", resolution_deg=4, engine="scikit-fmm").plan(p)
    assert rerun.stats["narrow_band_rerun"] is True
    assert rerun.stats["u_start"] == ref.stats["u_start"] and np.array_equal(rerun.waypoints, ref.waypoints)
    # the compiled early stop watching the wrong nodes (the goal's): the start is left inf, the planner reruns
    monkeypatch.setattr(fm, "_start_box", lambda problem, shape, q_lo, h: np.array(
        [np.ravel_multi_index(tuple(np.round((np.asarray(problem.goal) - q_lo) / h).astype(int)), shape)]))
    rerun = get_planner("fast_marching", resolution_deg=4, search_direction="forward").plan(p)
    assert rerun.stats["narrow_band_rerun"] is True
    assert rerun.stats["u_start"] == ref.stats["u_start"] and np.array_equal(rerun.waypoints, ref.waypoints)


def test_new_fast_marching_options_are_validated():
    for bad in ({"relax_rounds": -1}, {"relax_rounds": 1.5}, {"narrow_band": "yes"}, {"engine": "fmm"}):
        with pytest.raises(PlannerOptionError):
            get_planner("fast_marching", **bad)
    plan = get_planner("fast_marching", resolution_deg=6, relax_rounds=0).plan(load_scenario("two-link"))
    assert plan.status is PlanStatus.EXACT and plan.stats["relax_moves"] == 0


def test_a_gradient_that_runs_into_an_obstacle_falls_back_to_the_node_descent():
    """A random cluttered problem where the interpolated gradient leads into a cell with no finite corner.

    Before, the planner failed there; now the node descent takes over. Oracle: ``dijkstra`` on the
    same spacing (its lattice path; the node descent follows u on the same 3^n - 1 stencil).
    """
    from benchmarks.perf.optimality import random_cluttered_problem

    p = random_cluttered_problem(2)
    plan = get_planner("fast_marching", resolution_deg=4).plan(p)
    assert "no defined gradient" in plan.stats["gradient_failed"]
    assert plan.status is PlanStatus.EXACT and plan.stats["descent"] == "nodes" and p.path_valid(plan.waypoints)
    d = get_planner("dijkstra", resolution_deg=4).plan(p)
    assert d.solved and p.path_static_cost_exact(plan.waypoints) <= 1.1 * d.cost

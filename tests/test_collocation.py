"""CasADi/Ipopt direct collocation, checked against oracles that are not its own code: Pinocchio's
RNEA and scipy's quintic Hermite on the output trajectory, scipy's quadrature for the cost, the 1e-4
limit rule, closed-form infeasibility; the cached NLP against a fresh one; multistart against its
starts run one by one; iteration budgets."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from benchmarks.metrics import evaluate
from benchmarks.scenarios import load_scenario
from planners import Budget, PlannerOptionError, PlanStatus, get_planner, planner_info
from planners.base import UnknownPlannerError
from planners.optimisation import solver as solver_mod
from planners.optimisation.collocation import CollocationPlanner, collocation_timings
from planners.optimisation.transcription import CallData
from planners.problem.obstacles import Box, Circle, Floor

pytest.importorskip("pinocchio")
from pinocchio_oracle import TrajectoryOracle

#: small N keeps the default run short; the default N = 50 runs in the slow tests
N_TEST = 20
BUDGET = Budget(time_limit_s=300)  # generous: a loaded machine must not turn a test into a timeout
TOL = 1e-4  # the project's limit rule: every limit within 1e-4 relative


def _plan(problem, **options):
    return get_planner("collocation", **options).plan(problem, BUDGET)


def _two_link():
    """two-link at T = 2 s: at its own T = 1.5 s joint 1 cannot cover 150 deg under its limits
    (see test_too_short_a_duration_is_a_proven_failure)."""
    return load_scenario("two-link").replace(duration_s=2.0)


def _scenario(name):
    return _two_link() if name == "two-link" else load_scenario(name)


def _check_dynamic(problem, plan, S: int = 10) -> TrajectoryOracle:
    """Every limit within 1e-4 on a grid 64 x finer than the knots, torques from Pinocchio on scipy's
    quintic through the output's knots; the cost against scipy's quadrature; path validity."""
    assert plan.status is PlanStatus.EXACT, plan.message
    tr = plan.trajectory
    assert tr is not None
    np.testing.assert_allclose(tr.q[[0, -1]], [problem.start, problem.goal], atol=1e-9)
    np.testing.assert_allclose(tr.qd[[0, -1]], 0.0, atol=1e-9)  # rest to rest
    assert tr.times[0] == 0 and tr.times[-1] == pytest.approx(problem.duration_s)
    oracle = TrajectoryOracle(problem, tr, S)
    # the output samples are the quintic Hermite of their knots (scipy's construction), C2
    q, qd, qdd = oracle.kinematics(tr.times)
    np.testing.assert_allclose(tr.q, q, atol=1e-9)
    np.testing.assert_allclose(tr.qd, qd, atol=1e-8)
    np.testing.assert_allclose(tr.qdd, qdd, atol=1e-6)
    # the trajectory's torques are Pinocchio's RNEA of it
    np.testing.assert_allclose(tr.tau, oracle.torques(tr.q, tr.qd, tr.qdd), atol=1e-8)
    for kind, excess in oracle.worst_excess(64).items():
        assert excess <= TOL, f"{kind} exceeds its limit by {excess:.3g} (relative) between the samples"
    assert problem.path_valid(tr.q)
    # plan.cost is the trapezoid rule on 10 samples per interval: within 5e-4 of the adaptive quadrature
    # (measured 0.6-1.4e-4 on thesis-lift, heavy-lift, shelf at N = 20)
    assert plan.cost == pytest.approx(oracle.cost(), rel=5e-4)
    return oracle


def _check_static(problem, plan) -> None:
    assert plan.status is PlanStatus.EXACT, plan.message
    wp = plan.waypoints
    np.testing.assert_allclose(wp[[0, -1]], [problem.start, problem.goal], atol=1e-9)
    assert plan.trajectory is None
    assert problem.path_valid(wp)
    # the closed-form segment integral against scipy's quadrature of the static rate on the polyline
    from scipy.integrate import quad

    W = problem.torque_weight

    def rate(s, a, b):
        q = a + s * (b - a)
        return (float(np.sum((W * problem.arm.static_torques(q)) ** 2)) + problem.length_weight) * np.linalg.norm(b - a)

    exact = sum(quad(rate, 0.0, 1.0, args=(a, b), epsrel=1e-10)[0] for a, b in itertools.pairwise(wp))
    assert plan.stats["static_cost_exact"] == pytest.approx(exact, rel=1e-8)
    # the NLP's trapezoid sum of N = 20 points on thesis-lift's 13 rad fold is within 5 % of the integral
    assert plan.cost == pytest.approx(exact, rel=5e-2)
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    assert np.ptp(seg) < 1e-4 * np.mean(seg)  # equal spacing


def test_registered_with_options_and_flags():
    info = planner_info("collocation")
    assert info["options"]["N"] == 50 and info["options"]["scheme"] == "hermite_simpson"
    assert info["options"]["acceleration_limits"] is True and info["options"]["verify_tolerance"] == 1e-4
    assert get_planner("collocation", mode="dynamic").produces_trajectory
    assert not get_planner("collocation", mode="static").produces_trajectory
    assert isinstance(get_planner("collocation"), CollocationPlanner)
    assert CollocationPlanner.supports_max_iterations


@pytest.mark.parametrize(
    "bad",
    [{"mode": "fast"}, {"scheme": "euler"}, {"N": 1}, {"N": 2.5}, {"warm_start_fraction": 1.5},
     {"tolerance": 0}, {"torque_margin": 1.0}, {"no_such_option": 1}, {"multistart": ["nowhere"]},
     {"multistart": []}, {"multistart": ["fold_j1+"]}, {"multistart": ["warm_start"]}, {"check_samples": 1}],
)
def test_bad_options_raise(bad):
    with pytest.raises(PlannerOptionError):
        get_planner("collocation", **bad)


def test_unknown_warm_start_planner_raises():
    with pytest.raises(UnknownPlannerError):
        get_planner("collocation", warm_start="no_such_planner")
    with pytest.raises(PlannerOptionError):
        get_planner("collocation", warm_start="dijkstra", warm_start_options={"no_such_option": 1})


@pytest.mark.parametrize("mode", ["static", "dynamic"])
@pytest.mark.parametrize("scenario", ["two-link", "thesis-lift"])
def test_converges_valid_and_every_limit_holds(scenario, mode):
    problem = _scenario(scenario)
    plan = _plan(problem, mode=mode, N=N_TEST)
    assert plan.stats["ipopt_status"] == "Solve_Succeeded"
    assert len(plan.waypoints) == N_TEST + 1
    if mode == "static":
        _check_static(problem, plan)
    else:
        _check_dynamic(problem, plan)
    json.loads(plan.to_json())  # the stats are JSON-ready


def test_acceleration_limits_are_kept_and_bind():
    """thesis-lift has |qdd| <= 8 rad/s^2. Collocation keeps it densely (Pinocchio oracle in
    _check_dynamic) and it binds: the answer uses it; with the limit off in the NLP the optimum breaks
    it several times over, and the dense check (still the problem's limits) says so."""
    problem = load_scenario("thesis-lift")
    plan = _plan(problem, N=N_TEST)
    oracle = _check_dynamic(problem, plan)
    _, _, _, qdd, _ = oracle.dense(16)
    assert np.max(np.abs(qdd) / problem.qdd_max) > 0.99  # active
    off = _plan(problem, N=N_TEST, acceleration_limits=False, max_refinements=0)
    assert off.status is PlanStatus.APPROXIMATE
    assert "acceleration exceeds its limit" in off.message
    assert TrajectoryOracle(problem, off.trajectory, 10).worst_excess(16)["acceleration"] > 1.0
    assert off.cost < plan.cost  # the limit costs something


def test_over_a_limit_by_half_a_percent_is_not_exact(monkeypatch):
    """The NLP is let to use 0.5 % more torque than the limit (its torque bound patched): without
    refinements the answer is over the limit by ~0.5 % (Pinocchio) and must come back approximate
    with the reason; with the back-off (the default) the over-limit is pulled in and the answer is
    exact and within 1e-4 (Pinocchio)."""
    problem = load_scenario("heavy-lift")
    real = CallData.tau_lim.fget
    monkeypatch.setattr(CallData, "tau_lim", property(lambda self: 1.005 * real(self)))
    over = _plan(problem, N=N_TEST, max_refinements=0)
    excess = TrajectoryOracle(problem, over.trajectory, 10).worst_excess(64)["torque"]
    assert 0.004 < excess < 0.02, excess  # the constructed overshoot is real (0.5 % at the points, more between)
    assert over.status is PlanStatus.APPROXIMATE and not over.stats["verified"]
    assert "torque exceeds its limit" in over.message
    fixed = _plan(problem, N=N_TEST)
    assert fixed.stats["refinements"] >= 1
    _check_dynamic(problem, fixed)


@pytest.mark.parametrize("deriv", [0, 1, 2])
@pytest.mark.parametrize("pieces", [1, 2, 3])
def test_bernstein_rows_are_scipys_and_bound_the_interpolant(deriv, pieces):
    """The NLP's limits between the knots are the inner Bernstein coefficients of q, qd, qdd of the quintic
    Hermite on every interval, split in ``pieces`` (``bernstein_inner``). Oracle: scipy's
    ``BPoly.from_derivatives``: the interval's quintic from the knots' values, and each piece's as a
    polynomial of its own from all six derivatives of scipy's quintic at the piece's ends; on random knots and
    interval lengths. And the convex hull property on dense samples of scipy's polynomial."""
    from scipy.interpolate import BPoly

    from planners.optimisation.hermite import bernstein_inner

    rng = np.random.default_rng(7 + deriv + 10 * pieces)
    n, N, d = 3, 6, 5 - deriv
    Q, QD, QDD = rng.normal(size=(n, N + 1)), 3 * rng.normal(size=(n, N + 1)), 20 * rng.normal(size=(n, N + 1))
    for h in (0.05, 0.4, 1.7):
        ours = np.stack(bernstein_inner(Q, QD, QDD, h, deriv, pieces))  # (inner, n, N)
        assert ours.shape == (pieces * d - 1, n, N)
        for j in range(n):
            for i in range(N):
                whole = BPoly.from_derivatives([0.0, h], [[Q[j, i], QD[j, i], QDD[j, i]],
                                                          [Q[j, i + 1], QD[j, i + 1], QDD[j, i + 1]]])
                ref = []
                for k in range(pieces):
                    a, b = k * h / pieces, (k + 1) * h / pieces
                    bp = BPoly.from_derivatives([a, b], [[whole(a, nu) for nu in range(3)],
                                                         [whole(b, nu) for nu in range(3)]])
                    for _ in range(deriv):
                        bp = bp.derivative()
                    c = bp.c[:, 0]
                    ref += list(c[1:] if k < pieces - 1 else c[1:-1])
                    if k == 0:  # the ends are the knot values, which the NLP bounds as variables
                        assert c[0] == pytest.approx((Q, QD, QDD)[deriv][j, i], rel=1e-9, abs=1e-9)
                    v = bp(np.linspace(a, b, 1001))
                    assert c.min() - 1e-9 * np.ptp(c) <= v.min() and v.max() <= c.max() + 1e-9 * np.ptp(c)
                ref = np.array(ref)
                np.testing.assert_allclose(ours[:, j, i], ref, rtol=1e-8, atol=1e-8 * np.max(np.abs(ref)))


def test_limits_between_the_knots_hold_without_a_margin():
    """With the Bernstein rows the speed and acceleration limits hold everywhere between the knots with no
    reserve (``speed_margin`` 0, the default): on thesis-lift the acceleration limit binds and the dense
    excess (Pinocchio's oracle, 64 samples per interval) stays within Ipopt's bound relaxation, 1e-6, in
    one solve; a margin only gives cost away."""
    problem = load_scenario("thesis-lift")
    plan = _plan(problem, N=N_TEST)
    assert plan.status is PlanStatus.EXACT and plan.stats["refinements"] == 0
    worst = TrajectoryOracle(problem, plan.trajectory, 10).worst_excess(64)
    assert worst["acceleration"] <= 1e-6 and worst["speed"] <= 1e-6
    assert worst["acceleration"] > -1e-3  # it binds
    reserved = _plan(problem, N=N_TEST, speed_margin=3e-3)
    assert reserved.status is PlanStatus.EXACT and reserved.cost > plan.cost


def test_too_short_a_duration_is_a_proven_failure():
    """two-link at T = 1.5 s (the scenario's own is 2 s): joint 1 moves 150 deg = 2.618 rad with |qd| <= 2,
    |qdd| <= 8, which takes at least 2.618 / 2 + 2 / 8 = 1.559 s (accelerate, cruise, brake): no solve, a
    failure that says why."""
    problem = load_scenario("two-link").replace(duration_s=1.5)
    assert np.rad2deg(problem.goal[0] - problem.start[0]) == pytest.approx(150)
    plan = _plan(problem, N=N_TEST)
    assert plan.status is PlanStatus.FAILED
    assert "joint 1" in plan.message and "1.559 s" in plan.message, plan.message
    # and at 1.6 s it is feasible
    assert _plan(problem.replace(duration_s=1.6), N=N_TEST).status.solved


def test_cached_nlp_equals_a_fresh_build_and_keeps_no_state():
    """thesis-lift and heavy-lift share an NLP shape (3 joints, no obstacles): solved in one process
    through one cached solver, each answer equals a fresh build's, in either order."""
    a, b = load_scenario("thesis-lift"), load_scenario("heavy-lift")
    solver_mod.clear_cache()
    a1 = _plan(a, N=N_TEST)
    b1 = _plan(b, N=N_TEST)
    a2 = _plan(a, N=N_TEST)
    assert not a1.stats["nlp_cached"] and b1.stats["nlp_cached"] and a2.stats["nlp_cached"]
    solver_mod.clear_cache()
    b2 = _plan(b, N=N_TEST)
    assert not b2.stats["nlp_cached"]
    for x, y in ((a1, a2), (b1, b2)):
        assert x.status is y.status is PlanStatus.EXACT
        np.testing.assert_allclose(x.waypoints, y.waypoints, rtol=0, atol=1e-10)
        assert x.cost == pytest.approx(y.cost, rel=1e-12)
        assert x.stats["iterations"] == y.stats["iterations"]
    assert abs(a1.cost - b1.cost) > 1.0  # two different problems, really


def test_cached_static_nlp_with_two_obstacle_layouts():
    """The obstacles' geometry is a parameter: two disc placements share one static NLP, and each answer
    equals a fresh build's and avoids its own disc (shapely-free: the problem's clearance)."""
    p1 = _blocked_two_link()
    p2 = p1.replace(obstacles=(Circle(tuple(np.add(p1.obstacles[0].center_m, (0.05, -0.04))), 0.07),
                               *p1.obstacles[1:]))
    solver_mod.clear_cache()
    x1, x2 = _plan(p1, mode="static", N=N_TEST), _plan(p2, mode="static", N=N_TEST)
    assert x2.stats["attempts"][0]["nlp_cached"]  # its first solve (a refinement may add checks: a new shape)
    solver_mod.clear_cache()
    y2 = _plan(p2, mode="static", N=N_TEST)
    np.testing.assert_allclose(x2.waypoints, y2.waypoints, rtol=0, atol=1e-10)
    for p, x in ((p1, x1), (p2, x2)):
        _check_static(p, x)
        assert np.min(p.clearance(x.waypoints)) > 0


def test_multistart_returns_the_best_start_and_its_spread():
    """Each start run alone gives the cost multistart records for it; the plan is the cheapest exact one."""
    problem = load_scenario("thesis-lift")
    starts = ["straight_line", "fold_j3+", "fold_j3-"]
    ms = _plan(problem, N=N_TEST, multistart=starts)
    costs = ms.stats["multistart_costs"]
    assert list(costs) == starts
    alone = {s: _plan(problem, N=N_TEST, multistart=[s]) for s in starts}
    for s in starts:
        assert costs[s] == pytest.approx(alone[s].cost, rel=1e-9)
    exact = {s: p.cost for s, p in alone.items() if p.status is PlanStatus.EXACT}
    best = min(exact, key=exact.get)
    assert ms.stats["multistart_best"] == best and ms.cost == pytest.approx(exact[best], rel=1e-12)
    solved = [c for c in costs.values() if np.isfinite(c)]
    assert ms.stats["multistart_spread"] == pytest.approx((max(solved) - min(solved)) / min(solved))
    assert ms.stats["iterations"] == sum(p.stats["iterations"] for p in alone.values())
    _check_dynamic(problem, ms)


def test_multistart_skips_an_unregistered_planner(monkeypatch):
    import planners.optimisation.collocation as col

    monkeypatch.setitem(col._START_PLANNERS, "fast_marching", ("no_such_planner_xyz", {}))
    plan = _plan(_two_link(), N=N_TEST, multistart=["straight_line", "fast_marching"])
    assert "fast_marching" in plan.stats["multistart_skipped"]
    assert list(plan.stats["multistart_costs"]) == ["straight_line"]


def test_iteration_budget_is_respected_and_repeats():
    problem = load_scenario("thesis-lift")
    capped = [get_planner("collocation", N=N_TEST).plan(problem, Budget(time_limit_s=300, max_iterations=7))
              for _ in range(2)]
    for p in capped:
        assert p.status is PlanStatus.TIMEOUT and p.stats["iterations"] <= 7
        assert "iteration budget" in p.message
    assert capped[0].stats["objective"] == capped[1].stats["objective"]
    # a cap the solve does not reach: the same answer twice, iterations within the cap
    runs = [get_planner("collocation", N=N_TEST, multistart=["straight_line", "fold_j3-"]).plan(
        problem, Budget(time_limit_s=300, max_iterations=400)) for _ in range(2)]
    for p in runs:
        assert p.stats["iterations"] <= 400
    np.testing.assert_array_equal(runs[0].waypoints, runs[1].waypoints)
    # the cap counts every Ipopt run of the call (multistart included): one iteration short of what the
    # two starts took
    need = runs[0].stats["iterations"]
    tight = get_planner("collocation", N=N_TEST, multistart=["straight_line", "fold_j3-"]).plan(
        problem, Budget(time_limit_s=300, max_iterations=need - 1))
    assert tight.stats["iterations"] <= need - 1


def test_time_budget_is_a_status():
    problem = load_scenario("thesis-lift")
    plan = get_planner("collocation", N=50).plan(problem, Budget(time_limit_s=0.05))
    assert plan.status is PlanStatus.TIMEOUT


def test_trapezoidal_scheme_and_hermite_simpson_accuracy():
    """Hermite-Simpson (the default) is the more accurate scheme at equal N, and its error falls with N:
    the NLP's own torques against Pinocchio's RNEA on the output trajectory."""
    problem = _two_link()

    def residual(plan, S=10):
        o = TrajectoryOracle(problem, plan.trajectory, S)
        tr = plan.trajectory
        return float(np.max(np.abs(o.torques(tr.q, tr.qd, tr.qdd) - tr.tau))), plan.stats["tau_residual_Nm"]

    trap = _plan(problem, N=N_TEST, scheme="trapezoidal")
    assert trap.status.solved and trap.stats["ipopt_status"] == "Solve_Succeeded"
    hs = _plan(problem, N=N_TEST)
    hs_fine = _plan(problem, N=2 * N_TEST)
    _check_dynamic(problem, hs_fine)
    assert residual(hs)[0] < 1e-8  # the output's own torques are the RNEA of it
    assert hs.stats["tau_residual_Nm"] < 0.2 * trap.stats["tau_residual_Nm"]
    assert hs_fine.stats["tau_residual_Nm"] < 0.75 * hs.stats["tau_residual_Nm"]
    assert trap.cost == pytest.approx(hs.cost, rel=3e-2)
    assert hs_fine.cost == pytest.approx(hs.cost, rel=1e-2)
    if trap.stats["tau_residual_Nm"] > 0.02 * np.max(problem.tau_max):
        assert trap.status is PlanStatus.APPROXIMATE and "increase N" in trap.message


@pytest.mark.parametrize("scenario", ["two-link", "thesis-lift"])
def test_static_warm_start_from_dijkstra_is_no_worse(scenario):
    """Ipopt started from dijkstra's (feasible) path must not end above it on the same objective."""
    problem = _scenario(scenario)
    dj = get_planner("dijkstra", resolution_deg=10).plan(problem, BUDGET)
    assert dj.solved
    dj_cost = problem.path_static_cost(dj.waypoints)
    plan = _plan(problem, mode="static", N=30, warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    assert plan.stats["warm_start_status"] == "exact"
    assert plan.stats["warm_start_static_cost"] == pytest.approx(dj_cost)
    assert plan.status is PlanStatus.EXACT and problem.path_valid(plan.waypoints)
    assert plan.cost <= dj_cost


def test_dynamic_warm_start_from_dijkstra_small():
    """The warm-started dynamic run (the slow suite runs it at N = 50 on three scenarios) at N = 20 on
    thesis-lift: every limit densely (Pinocchio), and the evaluator scores the trajectory as it is."""
    problem = load_scenario("thesis-lift")
    plan = _plan(problem, N=N_TEST, warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    assert plan.stats["initial_guess"] == "warm_start"
    _check_dynamic(problem, plan)
    ev = evaluate(problem, plan, toppra=False)
    assert ev["valid"] and ev["dynamic_cost_N2m2s"] == pytest.approx(plan.cost, rel=1e-6)


def test_warm_start_that_fails_falls_back_to_the_straight_line():
    problem = _two_link()
    plan = get_planner("collocation", mode="static", N=N_TEST, warm_start="collocation",
                       warm_start_options={"mode": "static", "N": N_TEST, "max_iterations": 1}).plan(problem, BUDGET)
    _check_static(problem, plan)
    assert plan.stats["warm_start_status"] != "exact"
    assert "started from the straight line" in plan.message


def _blocked_two_link():
    """two-link with a disc centred on link 2 half way along the straight joint path (start and goal
    clear), a box and a floor nearby; T = 3 s."""
    p = load_scenario("two-link")
    mid = p.arm.joint_positions((p.start + p.goal) / 2)
    centre = tuple(float(v) for v in (mid[1] + mid[2]) / 2)
    p = p.replace(obstacles=(Circle(centre, 0.08), Floor(-1.2), Box((-0.9, 0.55), (-0.6, 0.7))),
                  link_radius_m=0.01, duration_s=3.0)
    assert not p.path_valid(np.linspace(p.start, p.goal, 50)) and p.is_valid(p.start) and p.is_valid(p.goal)
    return p


def test_obstacles_are_avoided_static_cold():
    problem = _blocked_two_link()
    plan = _plan(problem, mode="static", N=N_TEST)
    _check_static(problem, plan)
    assert np.min(problem.clearance(plan.waypoints)) > 0


def test_obstacles_dynamic_needs_a_way_out_of_the_straight_line():
    """From the straight line through the disc Ipopt may converge to local infeasibility; warm-started
    from dijkstra it solves, clear of the disc at every dense sample."""
    problem = _blocked_two_link()
    cold = _plan(problem, mode="dynamic", N=N_TEST)
    if not cold.solved:
        assert cold.status is PlanStatus.FAILED and "warm_start='dijkstra'" in cold.message
    warm = _plan(problem, mode="dynamic", N=N_TEST, warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    _check_dynamic(problem, warm)
    assert np.min(problem.clearance(warm.trajectory.q)) > 0


@pytest.mark.parametrize("mode", ["static", "dynamic"])
def test_infeasible_problem_fails_with_a_reason(mode):
    """Straight down to straight up: both ends need no torque, but q1 must pass 0 deg, where joint 1
    has to hold at least k1 - k2 = 15.2 N·m (with any q2) against a 10 N·m limit."""
    problem = load_scenario("two-link")
    problem = problem.replace(start=np.deg2rad([-90.0, 0.0]), goal=np.deg2rad([90.0, 0.0]),
                              tau_max=np.array([10.0, 30.0]), duration_s=3.0)
    k = problem.arm.gravity_coefficients()
    assert k[0] - k[1] > problem.tau_max[0]  # the proof above
    assert problem.is_valid(problem.start) and problem.is_valid(problem.goal)
    plan = get_planner("collocation", mode=mode, N=N_TEST).plan(problem, Budget(time_limit_s=300))
    assert plan.status is PlanStatus.FAILED
    assert plan.waypoints is None and plan.trajectory is None
    assert "Infeasible" in plan.stats["ipopt_status"]
    assert "torque limit is broken (joint 1" in plan.message, plan.message


def test_quiet_unless_verbose(capfd):
    problem = _two_link()
    get_planner("collocation", N=N_TEST).plan(problem, Budget(time_limit_s=300))
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""
    get_planner("collocation", N=N_TEST).plan(problem, Budget(time_limit_s=300, verbose=True))
    assert "Ipopt" in capfd.readouterr().out


def test_timings_rows():
    rows = collocation_timings(_two_link(), Ns=(10,), warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    assert [(r["start"], r["expand"], r["call"]) for r in rows] == [
        ("cold", True, 1), ("cold", True, 2), ("cold", False, 1), ("cold", False, 2), ("warm", True, 0)]
    # the warm start runs Ipopt with the adaptive barrier update: another solver of the same shape
    assert [r["nlp_cached"] for r in rows] == [False, True, False, True, False]
    for r in rows:
        assert r["status"] in ("exact", "approximate") and r["iterations"] > 0
        assert 0 < r["eval_share"] < 1 and r["ipopt_time_s"] > 0
    assert rows[0]["build_time_s"] > 0 and rows[1]["build_time_s"] == 0
    # expand or not, cached or not, the same NLP: the same answer
    for r in rows[1:4]:
        assert r["cost"] == pytest.approx(rows[0]["cost"], rel=1e-6)


def test_box_and_floor_constraints_are_the_problems_own_geometry():
    """A box the straight line hits, and a floor: the solution clears both by the problem's own distances."""
    p = _two_link()
    q = (p.start + p.goal) / 2
    tip = p.arm.tip(q)
    p = p.replace(obstacles=(Box((tip[0] - 0.05, tip[1] - 0.05), (tip[0] + 0.05, tip[1] + 0.05)), Floor(-0.95)),
                  link_radius_m=0.005)
    assert not p.path_valid(np.linspace(p.start, p.goal, 50))
    plan = _plan(p, mode="static", N=N_TEST)
    _check_static(p, plan)
    assert np.min(p.link_clearances(plan.waypoints[1:-1])) > 0


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["static", "dynamic"])
@pytest.mark.parametrize("scenario", ["thesis-lift", "heavy-lift", "shelf"])
def test_default_n_warm_started(scenario, mode):
    problem = load_scenario(scenario)
    plan = get_planner("collocation", mode=mode, warm_start="dijkstra",
                       warm_start_options={"resolution_deg": 10}).plan(problem, Budget(time_limit_s=120))
    if mode == "static":
        _check_static(problem, plan)
        assert plan.cost <= plan.stats["warm_start_static_cost"]
    else:
        _check_dynamic(problem, plan)


@pytest.mark.slow
def test_default_multistart_at_default_n():
    """The default multistart at N = 50 on thesis-lift: every start ends exact, the winner keeps every
    limit densely (Pinocchio), it is no worse than any start, the spread is recorded. (Without acceleration limits
    thesis-lift has two basins, 3353.6 and 3508, the wrist folded either way; under |qdd| <= 8 rad/s^2
    the starts' optima lie within 0.02 % of each other, at ~4096.5.)"""
    problem = load_scenario("thesis-lift")
    ms = get_planner("collocation", multistart=True).plan(problem, Budget(time_limit_s=300))
    _check_dynamic(problem, ms)
    costs = [c for c in ms.stats["multistart_costs"].values() if np.isfinite(c)]
    assert len(costs) >= 4 and ms.cost <= min(costs) + 1e-9
    assert set(ms.stats["multistart_status"].values()) == {"exact"}
    print(f"\nthesis-lift multistart: {ms.stats['multistart_costs']}, spread {ms.stats['multistart_spread']:.3%}")


def test_initial_path_starts_the_solve_and_bad_paths_are_refused():
    """``initial_path``: the given waypoints are the start (no planner runs); a malformed path is a clear error."""
    pb = load_scenario("two-link")
    start = get_planner("dijkstra", resolution_deg=10).plan(pb)
    wp = np.asarray(start.waypoints)
    plan = get_planner("collocation", mode="static", N=20, initial_path=wp.tolist()).plan(pb)
    assert plan.status.value == "exact" and pb.path_valid(plan.waypoints)
    assert plan.stats["initial_guess"] == "warm_start"
    assert plan.stats["warm_start_static_cost"] == pytest.approx(pb.path_static_cost(wp), rel=1e-12)
    assert "warm_start_time_s" not in plan.stats  # no warm-start planner ran
    for bad in ([[0.0, 0.0]], [[0.0, np.nan], [1.0, 1.0]], [0.0, 1.0]):
        with pytest.raises(ValueError, match="initial_path"):
            get_planner("collocation", mode="static", initial_path=bad)

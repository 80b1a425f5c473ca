"""CasADi/Ipopt direct collocation: converges, its answers hold up when re-checked densely with the
numpy dynamics, warm starts from dijkstra never end worse, infeasibility and budgets are statuses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.metrics import evaluate
from benchmarks.scenarios import load_scenario
from dynamics.timing import fixed_duration_trajectory
from planners import Budget, PlannerOptionError, PlanStatus, get_planner, planner_info
from planners.base import UnknownPlannerError
from planners.optimisation.collocation import CollocationPlanner, collocation_timings
from planners.problem.obstacles import Box, Circle, Floor

SCENARIOS = ("two-link", "thesis-lift")
#: small N keeps the default run short; the default N = 50 runs in the slow tests
N_TEST = 20
BUDGET = Budget(time_limit_s=60)


def _plan(problem, **options):
    return get_planner("collocation", **options).plan(problem, BUDGET)


def _dynamic_cost(tr) -> float:
    """integral of tau^T W tau dt (W = identity in these scenarios), tau recomputed by the numpy RNEA."""
    return float(np.trapezoid(np.sum(tr.tau**2, axis=1), tr.times))


def _check_solution(problem, plan, mode: str) -> None:
    """What must hold for any solved collocation plan, re-measured here, not read from its stats."""
    assert plan.status.solved, plan.message
    assert plan.stats["verified"], plan.message
    wp = plan.waypoints
    np.testing.assert_allclose(wp[0], problem.start, atol=1e-9)
    np.testing.assert_allclose(wp[-1], problem.goal, atol=1e-9)
    if mode == "static":
        assert plan.trajectory is None
        assert problem.path_valid(wp)
        assert plan.cost == pytest.approx(problem.path_static_cost(wp), rel=1e-12)
        # the NLP's coarse trapezoid sum and the closed-form integral of the same polyline agree
        # (N = 20 points on thesis-lift's 13 rad fold: 3 % apart)
        assert plan.stats["objective"] == pytest.approx(problem.path_static_cost_exact(wp), rel=5e-2)
        seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
        assert np.ptp(seg) < 1e-4 * np.mean(seg)  # equal spacing
        return
    tr = plan.trajectory
    assert tr is not None
    assert tr.times[0] == 0 and tr.times[-1] == pytest.approx(problem.duration_s)
    np.testing.assert_allclose(tr.qd[[0, -1]], 0.0, atol=1e-9)  # rest to rest
    assert problem.path_valid(tr.q)
    tau = problem.arm.inverse_dynamics(tr.q, tr.qd, tr.qdd)
    np.testing.assert_allclose(tr.tau, tau, atol=1e-9)
    assert np.all(np.abs(tau) <= problem.tau_max * 1.02)
    assert np.all(np.abs(tr.qd) <= problem.qd_max * 1.02)
    assert plan.cost == pytest.approx(_dynamic_cost(tr), rel=1e-9)
    # velocity consistent with position: finite differences of q against qd (the scheme's interpolant)
    qd_fd = np.gradient(tr.q, tr.times, axis=0)
    assert np.max(np.abs(qd_fd[1:-1] - tr.qd[1:-1])) < 0.05 * np.max(problem.qd_max)
    # the solution's own torques match the dense inverse dynamics to a small fraction of the limits
    assert plan.stats["tau_residual_Nm"] < 0.02 * np.max(problem.tau_max)
    # the NLP's quadrature and the dense integral agree
    assert plan.stats["objective"] == pytest.approx(plan.cost, rel=1e-2)


def test_registered_with_options_and_flags():
    info = planner_info("collocation")
    assert info["options"]["N"] == 50 and info["options"]["scheme"] == "hermite_simpson"
    assert get_planner("collocation", mode="dynamic").produces_trajectory
    assert not get_planner("collocation", mode="static").produces_trajectory
    assert isinstance(get_planner("collocation"), CollocationPlanner)


@pytest.mark.parametrize(
    "bad",
    [{"mode": "fast"}, {"scheme": "euler"}, {"N": 1}, {"N": 2.5}, {"warm_start_fraction": 1.5},
     {"tolerance": 0}, {"torque_margin": 1.0}, {"no_such_option": 1}],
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
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_converges_valid_and_verified(scenario, mode):
    problem = load_scenario(scenario)
    plan = _plan(problem, mode=mode, N=N_TEST)
    assert plan.status is PlanStatus.EXACT, plan.message
    assert plan.stats["ipopt_status"] == "Solve_Succeeded"
    assert plan.stats["iterations"] > 0 and plan.stats["constraint_violation"] < 1e-6
    assert len(plan.waypoints) == N_TEST + 1
    _check_solution(problem, plan, mode)
    json.loads(plan.to_json())  # the stats are JSON-ready


def test_trapezoidal_scheme_and_hermite_simpson_accuracy():
    """Hermite-Simpson (the default) is the more accurate scheme at equal N, and its error falls with N.

    Measured on two-link (max |tau residual|, N = 20 / 40 / 80 / 160): Hermite-Simpson 0.19 / 0.11 /
    0.05 / 0.014 N·m; trapezoidal 4.8 / 4.4 / 6.0 / 4.9 N·m (its knot accelerations converge slowly),
    so the trapezoidal answer fails the 2 % verification and comes back approximate.
    """
    problem = load_scenario("two-link")
    trap = _plan(problem, N=N_TEST, scheme="trapezoidal")
    assert trap.status.solved and trap.stats["ipopt_status"] == "Solve_Succeeded"
    assert problem.path_valid(trap.trajectory.q)
    hs = _plan(problem, N=N_TEST)
    hs_fine = _plan(problem, N=2 * N_TEST)
    _check_solution(problem, hs_fine, "dynamic")
    assert hs.stats["tau_residual_Nm"] < 0.2 * trap.stats["tau_residual_Nm"]
    assert hs_fine.stats["tau_residual_Nm"] < 0.75 * hs.stats["tau_residual_Nm"]
    # the same local optimum: costs within a few percent, converging from above
    assert trap.cost == pytest.approx(hs.cost, rel=3e-2)
    assert hs_fine.cost == pytest.approx(hs.cost, rel=1e-2)
    if not trap.stats["verified"]:
        assert trap.status is PlanStatus.APPROXIMATE and "verification failed" in trap.message


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_static_warm_start_from_dijkstra_is_no_worse(scenario):
    """Ipopt started from dijkstra's (feasible) path must not end above it on the same objective."""
    problem = load_scenario(scenario)
    dj = get_planner("dijkstra", resolution_deg=10).plan(problem, BUDGET)
    assert dj.solved
    dj_cost = problem.path_static_cost(dj.waypoints)
    plan = _plan(problem, mode="static", N=30, warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    _check_solution(problem, plan, "static")
    assert plan.stats["warm_start_status"] == "exact"
    assert plan.stats["warm_start_static_cost"] == pytest.approx(dj_cost)
    assert plan.cost <= dj_cost
    print(f"\n{scenario}: static cost dijkstra 10 deg {dj_cost:.1f} -> collocation {plan.cost:.1f} "
          f"({100 * (1 - plan.cost / dj_cost):.1f} % lower)")


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_dynamic_warm_start_from_dijkstra_is_no_worse_than_fixed_time_law(scenario):
    problem = load_scenario(scenario)
    dj = get_planner("dijkstra", resolution_deg=10).plan(problem, BUDGET)
    assert dj.solved
    fixed = _dynamic_cost(fixed_duration_trajectory(problem.arm, dj.waypoints, problem.duration_s, 801))
    plan = _plan(problem, mode="dynamic", N=N_TEST, warm_start="dijkstra",
                 warm_start_options={"resolution_deg": 10})
    _check_solution(problem, plan, "dynamic")
    assert plan.cost <= fixed
    # and against the evaluator's own score of the dijkstra plan (fixed-T law along its B-spline fit),
    # which also scores the collocation trajectory as it is
    ev_dj = evaluate(problem, dj, toppra=False)["dynamic_cost_N2m2s"]
    ev_col = evaluate(problem, plan, toppra=False)
    assert ev_col["valid"] and ev_col["dynamic_cost_N2m2s"] == pytest.approx(plan.cost, rel=1e-6)
    assert plan.cost <= ev_dj
    print(f"\n{scenario}: dynamic cost, dijkstra path under the fixed-T law {fixed:.1f} (raw path) / "
          f"{ev_dj:.1f} (evaluator's B-spline) -> collocation {plan.cost:.1f}")


def test_warm_start_that_fails_falls_back_to_the_straight_line():
    problem = load_scenario("two-link")
    # a 0.001 s budget share: dijkstra cannot finish, collocation still solves from the straight line
    plan = get_planner("collocation", mode="static", N=N_TEST, warm_start="collocation",
                       warm_start_options={"mode": "static", "N": N_TEST, "max_iterations": 1}).plan(problem, BUDGET)
    _check_solution(problem, plan, "static")
    assert plan.stats["warm_start_status"] != "exact"
    assert "started from the straight line" in plan.message


def _blocked_two_link():
    """two-link with a disc centred on link 2 half way along the straight joint path (start and goal
    clear), a box and a floor nearby; T = 3 s (at 1.5 s joint 1 needs 1.75 rad/s on average against
    its 2 rad/s limit: no time for a detour)."""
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
    _check_solution(problem, plan, "static")
    assert np.min(problem.clearance(plan.waypoints)) > 0


def test_obstacles_dynamic_needs_a_way_out_of_the_straight_line():
    """From the straight line through the disc, Ipopt converges to local infeasibility (measured on
    three placements of the disc); warm-started from dijkstra it solves, and the message says so."""
    problem = _blocked_two_link()
    cold = _plan(problem, mode="dynamic", N=N_TEST)
    if not cold.solved:
        assert cold.status is PlanStatus.FAILED and "warm_start='dijkstra'" in cold.message
    else:
        _check_solution(problem, cold, "dynamic")
    warm = _plan(problem, mode="dynamic", N=N_TEST, warm_start="dijkstra", warm_start_options={"resolution_deg": 10})
    _check_solution(problem, warm, "dynamic")
    assert np.min(problem.clearance(warm.trajectory.q)) > 0
    assert warm.stats["initial_guess"] == "warm_start"


@pytest.mark.parametrize("mode", ["static", "dynamic"])
def test_infeasible_problem_fails_with_a_reason(mode):
    """Straight down to straight up: both ends need no torque, but q1 must pass 0 deg, where joint 1
    has to hold at least k1 - k2 = 15.2 N·m (with any q2) against a 10 N·m limit."""
    problem = load_scenario("two-link")
    problem = problem.replace(start=np.deg2rad([-90.0, 0.0]), goal=np.deg2rad([90.0, 0.0]),
                              tau_max=np.array([10.0, 30.0]))
    k = problem.arm.gravity_coefficients()
    assert k[0] - k[1] > problem.tau_max[0]  # the proof above
    assert problem.is_valid(problem.start) and problem.is_valid(problem.goal)
    plan = get_planner("collocation", mode=mode, N=N_TEST).plan(problem, Budget(time_limit_s=30))
    assert plan.status is PlanStatus.FAILED
    assert plan.waypoints is None and plan.trajectory is None
    assert "Infeasible" in plan.stats["ipopt_status"]
    assert "torque limit is broken (joint 1" in plan.message, plan.message


def test_time_and_iteration_budgets_are_statuses():
    problem = load_scenario("thesis-lift")
    plan = get_planner("collocation", N=50).plan(problem, Budget(time_limit_s=0.05))
    assert plan.status is PlanStatus.TIMEOUT
    plan = get_planner("collocation", N=N_TEST).plan(problem, Budget(time_limit_s=30, max_iterations=2))
    assert plan.status is PlanStatus.TIMEOUT
    assert plan.stats["ipopt_status"] == "Maximum_Iterations_Exceeded"
    assert "2 iterations" in plan.message


def test_quiet_unless_verbose(capfd):
    problem = load_scenario("two-link")
    get_planner("collocation", N=10).plan(problem, Budget(time_limit_s=30))
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""
    get_planner("collocation", N=10).plan(problem, Budget(time_limit_s=30, verbose=True))
    assert "Ipopt" in capfd.readouterr().out


def test_timings_rows():
    rows = collocation_timings(load_scenario("two-link"), Ns=(10,), warm_start="dijkstra",
                               warm_start_options={"resolution_deg": 10})
    assert [(r["start"], r["expand"]) for r in rows] == [("cold", True), ("cold", False), ("warm", True)]
    for r in rows:
        assert r["status"] == "exact" and r["iterations"] > 0
        assert 0 < r["eval_share"] < 1
        assert r["ipopt_time_s"] > 0 and r["build_time_s"] > 0
    # expand or not, the same NLP: the same answer
    assert rows[0]["cost"] == pytest.approx(rows[1]["cost"], rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["static", "dynamic"])
@pytest.mark.parametrize("scenario", ["thesis-lift", "heavy-lift", "shelf"])
def test_default_n_warm_started(scenario, mode):
    problem = load_scenario(scenario)
    plan = get_planner("collocation", mode=mode, warm_start="dijkstra",
                       warm_start_options={"resolution_deg": 10}).plan(problem, Budget(time_limit_s=120))
    _check_solution(problem, plan, mode)
    if mode == "static":
        assert plan.cost <= plan.stats["warm_start_static_cost"]


def test_box_and_floor_constraints_are_the_problems_own_geometry():
    """A box the straight line hits, and a floor: the solution clears both by the problem's own distances."""
    p = load_scenario("two-link")
    q = (p.start + p.goal) / 2
    tip = p.arm.tip(q)
    p = p.replace(obstacles=(Box((tip[0] - 0.05, tip[1] - 0.05), (tip[0] + 0.05, tip[1] + 0.05)), Floor(-0.95)),
                  link_radius_m=0.005)
    assert not p.path_valid(np.linspace(p.start, p.goal, 50))
    plan = _plan(p, mode="static", N=N_TEST)
    _check_solution(p, plan, "static")
    d = p.link_clearances(plan.waypoints[1:-1])
    assert np.min(d) > 0

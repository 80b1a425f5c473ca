"""OMPL planners behind the liftbench interface: kernels against the Problem, solving, seeds, objective, status."""

from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap

import geometry_oracle as oracle
import numpy as np
import pytest

pytest.importorskip("ompl")

from benchmarks.scenarios import load_scenario
from planners import Budget, PlannerOptionError, PlanStatus, available_planners, get_planner, planner_info
from planners.problem.obstacles import Box, Circle, Floor
from planners.sampling.ompl_measure import rrt_iteration_rates
from planners.sampling.ompl_planners import OMPL_PLANNERS, _ProblemKernels

# Runs stop on an iteration count, so that results do not depend on the machine's speed;
# the time limits are generous ceilings.
ITERS = 400
BUDGET = Budget(time_limit_s=20.0, seed=0, max_iterations=ITERS)


@pytest.fixture(scope="module")
def thesis():
    return load_scenario("thesis-lift")


@pytest.fixture(scope="module")
def two_link():
    return load_scenario("two-link")


def cluttered():
    """thesis-lift with a circle, a box and a floor and thick links: every obstacle kind."""
    p = load_scenario("thesis-lift")
    return p.replace(obstacles=(Circle((0.3, 0.45), 0.12), Box((-0.7, -0.2), (-0.5, 0.6)), Floor(-0.85)),
                     link_radius_m=0.03, name="cluttered")


def densely_valid(problem, waypoints, factor=5):
    """Valid when every segment is checked at a fifth of the problem's motion resolution."""
    fine = problem.replace(motion_resolution_rad=problem.motion_resolution_rad / factor)
    return fine.path_valid(waypoints)


def check_solution(problem, plan):
    assert plan.status is PlanStatus.EXACT, plan.message
    w = plan.waypoints
    assert w is not None and w.shape[1] == problem.n and len(w) >= 2
    np.testing.assert_allclose(w[0], problem.start, atol=1e-12)
    np.testing.assert_allclose(w[-1], problem.goal, atol=1e-12)
    assert densely_valid(problem, w)
    assert plan.cost == pytest.approx(problem.path_static_cost(w), rel=1e-12)
    times = [t for t, _ in plan.progress]
    costs = [c for _, c in plan.progress]
    assert times == sorted(times)
    assert all(b < a for a, b in itertools.pairwise(costs))


# ---------------------------------------------------------------- registry and options


def test_table_and_registry():
    for name in ("rrtstar", "rrtconnect", "informed_rrtstar"):
        assert name in OMPL_PLANNERS
        assert name in available_planners()
    info = planner_info("rrtstar")
    assert info["anytime"] and info["stochastic"]
    assert {"objective", "range", "goal_bias", "rewire_factor", "simplify"} <= set(info["options"])
    assert not planner_info("rrtconnect")["anytime"]


@pytest.mark.parametrize("name, opts", [
    ("rrtstar", {"objective": "torque"}),
    ("rrtstar", {"goal_bias": 1.5}),
    ("rrtstar", {"range": -1.0}),
    ("rrtstar", {"rewire_factor": 0}),
    ("rrtstar", {"motion_check": "sometimes"}),
    ("rrtconnect", {"rewire_factor": 2.0}),  # RRT-Connect does not rewire
    ("rrtconnect", {"goal_bias": 0.0}),  # nor sample the goal
    ("rrtstar", {"k_nearest": "yes"}),
    ("rrtstar", {"no_such_option": 1}),
])
def test_bad_options_raise(name, opts):
    with pytest.raises(PlannerOptionError):
        get_planner(name, **opts)


# ---------------------------------------------------------------- kernels against the Problem


@pytest.mark.parametrize("use_numba", [True, False])
def test_segment_cost_kernel_is_the_problem_closed_form(thesis, two_link, use_numba):
    rng = np.random.default_rng(1)
    weighted = thesis.replace(torque_weight=np.array([1.0, 0.5, 2.0]), length_weight=30.0)
    for problem in (thesis, two_link, weighted):
        k = _ProblemKernels(problem, use_numba=use_numba)
        n = problem.n
        count = 300 if use_numba else 60
        qa = rng.uniform(problem.q_min, problem.q_max, (count, n))
        step = rng.normal(size=(count, n)) * 10.0 ** rng.uniform(-9, 0.5, (count, 1))
        step[::5, 0] = 0.0  # a joint that does not move
        step[1::5, 1] = -step[1::5, 0]  # phi_2 constant
        qb = qa + step
        ref = problem.segment_static_cost_exact(qa, qb)
        mine = np.array([k.segment_cost(tuple(a) + tuple(b)) for a, b in zip(qa, qb, strict=True)])
        np.testing.assert_allclose(mine, ref, rtol=1e-9, atol=1e-12)
        # and it is the integral the ruler approximates
        assert k.segment_cost(tuple(qa[0]) + tuple(qb[0])) == pytest.approx(
            float(problem.segment_static_cost(qa[0], qb[0])), rel=1e-3)


@pytest.mark.parametrize("scenario", ["thesis-lift", "shelf", "two-link", "cluttered"])
def test_validity_kernel_agrees_with_problem(scenario):
    problem = cluttered() if scenario == "cluttered" else load_scenario(scenario)
    k = _ProblemKernels(problem)
    assert not k.slow_obstacles
    rng = np.random.default_rng(2)
    n = problem.n
    q = rng.uniform(problem.q_min - 0.05, problem.q_max + 0.05, (3000, n))
    ref = problem.is_valid(q)
    assert 0.2 < ref.mean() < 0.99  # both outcomes are exercised
    mine = np.array([k.state_ok(tuple(x)) for x in q])
    assert np.array_equal(mine, ref)
    count = 100 if problem.obstacles else 400  # Problem.motion_valid is slow with boxes
    qa = rng.uniform(problem.q_min, problem.q_max, (count, n))
    qb = qa + rng.normal(size=qa.shape) * 0.3
    ref_m = np.array([bool(problem.motion_valid(a, b)) for a, b in zip(qa, qb, strict=True)])
    assert 0.1 < ref_m.mean() < 0.95
    mine_m = np.array([k.motion_ok(tuple(a) + tuple(b)) for a, b in zip(qa, qb, strict=True)])
    assert np.array_equal(mine_m, ref_m)


def test_unknown_obstacle_falls_back_to_problem(thesis):
    class Wall:
        kind = "wall"

        def __init__(self):
            self._box = Box((0.2, -0.2), (0.3, 0.6))

        def segment_distance(self, a, b):
            return self._box.segment_distance(a, b)

    problem = thesis.replace(obstacles=(Wall(),))
    k = _ProblemKernels(problem)
    assert k.slow_obstacles
    rng = np.random.default_rng(3)
    q = rng.uniform(problem.q_min, problem.q_max, (200, problem.n))
    assert np.array_equal(np.array([k.state_ok(tuple(x)) for x in q]), problem.is_valid(q))
    # its motions go through the same certified check, run in Python with the obstacle's own distance:
    # the same verdicts as the compiled check with the box itself
    qa, qb = q[:30], q[:30] + rng.normal(size=(30, problem.n)) * 0.2
    box = thesis.replace(obstacles=(Box((0.2, -0.2), (0.3, 0.6)),))
    assert not problem.validity_data().compiled and box.validity_data().compiled
    np.testing.assert_array_equal(problem.motion_verdicts(qa, qb)[0], box.motion_verdicts(qa, qb)[0])
    assert np.array_equal([k.motion_ok(tuple(a) + tuple(b)) for a, b in zip(qa, qb, strict=True)],
                          box.motion_valid(qa, qb))


# ---------------------------------------------------------------- solving


@pytest.mark.parametrize("scenario", ["two-link", "thesis-lift"])
def test_rrtstar_solves(scenario):
    problem = load_scenario(scenario)
    plan = get_planner("rrtstar").plan(problem, BUDGET)
    check_solution(problem, plan)
    s = plan.stats
    assert s["ompl_status"] == "Exact solution" and s["ompl_planner"] == "RRTstar"
    assert s["iterations"] == ITERS and s["stop_reason"] == "iterations"
    assert s["vertices"] >= 2 and s["motion_cost_calls"] > s["iterations"]
    assert len(plan.progress) >= 2
    # OMPL's own best cost is the exact integral along the same path
    assert s["ompl_best_cost"] == pytest.approx(problem.path_static_cost_exact(plan.waypoints), rel=1e-9)
    # and it improved on the straight line's cost... or found something no worse
    assert plan.cost <= problem.path_static_cost(np.stack([problem.start, problem.goal])) * 1.001


def test_rrtstar_stops_on_time(two_link):
    plan = get_planner("rrtstar").plan(two_link, Budget(time_limit_s=0.3, seed=1))
    check_solution(two_link, plan)
    assert plan.stats["stop_reason"] == "time"
    # no timed assertion: the check that records a sample at or past the deadline is the one that stops
    # the solve (its time exceeds 0.3 s by the last iteration's length on a slow machine)
    times = [t for t, _ in plan.progress]
    assert times == sorted(times) and times[-1] <= plan.stats["ompl_solve_time_s"]
    assert sum(t >= 0.3 for t in times) <= 1


def test_same_seed_same_path(thesis):
    budget = Budget(time_limit_s=30.0, seed=7, max_iterations=250)
    a = get_planner("rrtstar").plan(thesis, budget)
    b = get_planner("rrtstar").plan(thesis, budget)
    c = get_planner("rrtstar").plan(thesis, Budget(time_limit_s=30.0, seed=8, max_iterations=250))
    assert a.status is b.status is c.status is PlanStatus.EXACT
    assert np.array_equal(a.waypoints, b.waypoints)
    assert a.cost == b.cost and a.progress[-1][1] == b.progress[-1][1]
    assert a.waypoints.shape != c.waypoints.shape or not np.array_equal(a.waypoints, c.waypoints)


def test_torque_objective_is_used(thesis):
    """Same seed, same iterations: the static objective's path has a much lower static cost."""
    static = get_planner("rrtstar", objective="static").plan(thesis, BUDGET)
    length = get_planner("rrtstar", objective="length").plan(thesis, BUDGET)
    check_solution(thesis, static)
    assert length.status is PlanStatus.EXACT
    assert length.stats["motion_cost_calls"] is None  # OMPL's C++ path length, no Python
    assert static.cost < 0.75 * length.cost
    # and the length objective really optimises length
    assert length.stats["path_length_rad"] < static.stats["path_length_rad"]


@pytest.mark.parametrize("name", ["rrtconnect", "informed_rrtstar", "bitstar", "sorrtstar", "rrt"])
def test_other_ompl_planners_run(thesis, name):
    plan = get_planner(name).plan(thesis, Budget(time_limit_s=20.0, seed=3, max_iterations=200))
    check_solution(thesis, plan)
    assert plan.stats["ompl_planner"] == OMPL_PLANNERS[name].ompl_class


def oracle_path_valid(problem, waypoints) -> bool:
    """Every segment valid at every 0.01 deg sample of the independent oracle (shapely, ERRATA torques)."""
    return bool(np.all(oracle.motion_report(problem, waypoints[:-1], waypoints[1:])["valid"]))


def test_obstacles_rrtconnect_shelf():
    problem = load_scenario("shelf")
    plan = get_planner("rrtconnect").plan(problem, Budget(time_limit_s=20.0, seed=0))
    check_solution(problem, plan)
    # the plan goes around the board: the oracle finds every segment of it clear, and the tip,
    # which starts below the board and ends above it, passes the board's height beside it
    assert oracle_path_valid(problem, plan.waypoints)
    board, r = problem.obstacles[0], problem.link_radius_m
    dense, _ = oracle.motion_samples(plan.waypoints[:-1], plan.waypoints[1:], np.deg2rad(0.05))
    tip = oracle.joint_points(problem, dense)[:, -1]
    assert tip[0, 1] < board.min_m[1] and tip[-1, 1] > board.max_m[1]
    level = (tip[:, 1] > board.min_m[1] - r) & (tip[:, 1] < board.max_m[1] + r)
    assert np.any(level)
    assert np.all((tip[level, 0] < board.min_m[0] - r) | (tip[level, 0] > board.max_m[0] + r))


def test_ompl_motion_validator_option(thesis):
    plan = get_planner("rrtstar", motion_check="ompl").plan(thesis, Budget(time_limit_s=20.0, seed=2,
                                                                          max_iterations=150))
    check_solution(thesis, plan)
    assert plan.stats["motion_checks"] is None and plan.stats["state_checks"] > 1000


def test_simplify_never_worsens(thesis):
    budget = Budget(time_limit_s=20.0, seed=4, max_iterations=200)
    raw = get_planner("rrtconnect").plan(thesis, budget)
    for objective in ("static", "length"):
        simp = get_planner("rrtconnect", simplify=True, objective=objective).plan(thesis, budget)
        check_solution(thesis, simp)
        s = simp.stats
        assert s["simplify_objective_after"] >= 0 and "simplify_kept" in s
        if objective == "static":
            assert simp.cost <= raw.cost + 1e-9


def test_range_and_goal_bias_are_applied(thesis):
    plan = get_planner("rrtstar", range=0.2, goal_bias=0.2, rewire_factor=0.5).plan(
        thesis, Budget(time_limit_s=20.0, seed=5, max_iterations=300))
    check_solution(thesis, plan)
    steps = np.linalg.norm(np.diff(plan.waypoints, axis=0), axis=1)
    assert steps.max() <= 0.2 + 1e-9


def test_k_nearest_false_uses_fewer_cost_calls(thesis):
    budget = Budget(time_limit_s=20.0, seed=6, max_iterations=300)
    knn = get_planner("rrtstar").plan(thesis, budget)
    disc = get_planner("rrtstar", k_nearest=False).plan(thesis, budget)
    check_solution(thesis, disc)
    assert disc.stats["motion_cost_calls"] < knn.stats["motion_cost_calls"] / 2


# ---------------------------------------------------------------- infeasible problems


def disconnected(two_link):
    """Both endpoints hold (they hang or stand straight, zero torque), nothing in between does."""
    return two_link.replace(goal=np.deg2rad([90.0, 0.0]), tau_max=np.array([4.0, 4.0]), name="disconnected")


@pytest.mark.parametrize("name", ["rrtstar", "rrtconnect", "informed_rrtstar"])
def test_infeasible_problem_is_a_status(two_link, name):
    problem = disconnected(two_link)
    assert not problem.invalid_reason(problem.start) and not problem.invalid_reason(problem.goal)
    plan = get_planner(name).plan(problem, Budget(time_limit_s=20.0, seed=0, max_iterations=3000))
    assert plan.status is PlanStatus.TIMEOUT
    assert plan.waypoints is None and not plan.solved and np.isnan(plan.cost)
    assert "no valid path reached the goal" in plan.message and "3000 iterations" in plan.message
    assert plan.stats["ompl_status"] in ("Approximate solution", "Timeout")
    if plan.stats["ompl_status"] == "Approximate solution":
        assert plan.stats["approximate_goal_distance_rad"] > 1.0
        assert "approximate solution ends" in plan.message


def test_accept_approximate(two_link):
    problem = disconnected(two_link)
    plan = get_planner("rrtstar", accept_approximate=True).plan(
        problem, Budget(time_limit_s=20.0, seed=0, max_iterations=1000))
    assert plan.status is PlanStatus.APPROXIMATE and plan.waypoints is not None
    np.testing.assert_allclose(plan.waypoints[0], problem.start)
    assert problem.path_valid(plan.waypoints)


def test_invalid_endpoint_never_reaches_ompl(two_link):
    bad = two_link.replace(goal=np.deg2rad([0.0, 0.0]), tau_max=np.array([2.0, 2.0]))
    plan = get_planner("rrtstar").plan(bad, BUDGET)
    assert plan.status is PlanStatus.INVALID_GOAL and "N·m" in plan.message


# ---------------------------------------------------------------- console and measurement


_SCRIPT = textwrap.dedent("""
    import sys
    from benchmarks.scenarios import load_scenario
    from planners import Budget, get_planner
    verbose = sys.argv[1] == "1"
    p = load_scenario("two-link")
    for name in ("rrtstar", "informed_rrtstar", "bitstar", "rrtconnect"):
        plan = get_planner(name).plan(p, Budget(time_limit_s=10, seed=0, max_iterations=50, verbose=verbose))
        print(name, plan.status)
""")


@pytest.mark.parametrize("verbose", [False, True])
def test_console_is_quiet_and_nothing_leaks(verbose):
    out = subprocess.run([sys.executable, "-c", _SCRIPT, "1" if verbose else "0"], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("exact") == 4
    text = out.stdout + out.stderr
    assert "leaked" not in text  # nanobind's report at interpreter exit
    if verbose:
        assert "RRTstar" in text and ("Info:" in text or "Debug:" in text)
    else:
        assert "Info:" not in text and "Debug:" not in text and "Warning:" not in text and "Error:" not in text


def test_iteration_rates(two_link):
    r = rrt_iteration_rates(two_link, seconds=0.3)
    for objective in ("length", "python_length", "static"):
        assert r[objective]["iterations_per_s"] > 0 and r[objective]["status"] == "exact"
    assert r["static"]["calls_per_iteration"] > 1
    assert r["ratio_static_to_length"] > 0


def test_an_exact_shelf_plan_is_valid_under_the_oracle():
    """rrtstar's exact plan on shelf (seed 0; 20 seeds of both planners: the slow test below) is valid at
    every 0.01 deg sample of the oracle."""
    _exact_plans_valid("rrtstar", range(1))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rrtstar", "informed_rrtstar"])
def test_exact_shelf_plans_over_20_seeds_are_valid_under_the_oracle(name):
    _exact_plans_valid(name, range(20))


def _exact_plans_valid(name, seeds):
    problem = load_scenario("shelf")
    exact = 0
    for seed in seeds:
        plan = get_planner(name).plan(problem, Budget(time_limit_s=60.0, seed=seed, max_iterations=2000))
        assert plan.status in (PlanStatus.EXACT, PlanStatus.TIMEOUT), plan.message
        if plan.status is PlanStatus.EXACT:
            exact += 1
            assert oracle_path_valid(problem, plan.waypoints), seed
    assert exact >= max(1, len(seeds) // 2)  # the test is about exact plans: most seeds give one

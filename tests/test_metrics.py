"""The evaluator against hand-computable cases, and its contract (keys, failures, validity)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import quad

from benchmarks.metrics import JOINT_METRICS, METRICS, evaluate
from benchmarks.scenarios import load_scenario
from dynamics import PlanarArm, Trajectory
from planners.base import Budget, Plan, PlanStatus, get_planner
from planners.problem import Problem
from planners.problem.obstacles import Circle
from planners.smoothing import smooth_plan

L, m, M = 0.5, 2.0, 1.0  # one link: length m, mass kg, payload kg
A, B = -np.pi / 2, np.pi / 3  # rotate from hanging down to 60 deg up


def one_link(gravity: float = 9.81, **kw) -> Problem:
    arm = PlanarArm([L], [m], payload=M, gravity=gravity)
    args = dict(arm=arm, q_min=[-np.pi], q_max=[np.pi], tau_max=[100.0], start=[A], goal=[B],
                qd_max=[2.0], qdd_max=[8.0], duration_s=2.0)
    args.update(kw)
    return Problem(**args)


def k_static(g: float = 9.81) -> float:
    return g * (m * L / 2 + M * L)  # tau = k cos q


def inertia() -> float:
    return m * L**2 / 3 + M * L**2  # about the joint


def F(q):  # antiderivative of cos^2
    return q / 2 + np.sin(2 * q) / 4


def line_plan(a=A, b=B, k=2) -> Plan:
    return Plan(PlanStatus.EXACT, "hand", np.linspace([a], [b], k))


def test_keys_are_exactly_metrics_and_types():
    out = evaluate(one_link(), line_plan())
    assert list(out) == list(METRICS)
    for name, (dtype, _, _) in METRICS.items():
        if name == "invalid_reason":
            assert out[name] == ""  # the path is valid
        elif name in JOINT_METRICS:
            assert len(json.loads(out[name])) == 1
        elif dtype == "str":
            assert isinstance(out[name], str)
        elif dtype == "boolean":
            assert isinstance(out[name], bool)
        else:
            assert isinstance(out[name], float)
    assert np.isnan(out["optimality_gap"])


@pytest.mark.parametrize("status", [PlanStatus.FAILED, PlanStatus.TIMEOUT, PlanStatus.INVALID_GOAL])
def test_failed_plan_gives_nans_not_an_error(status):
    pb = load_scenario("thesis-lift")
    out = evaluate(pb, Plan(status, "x", message="nothing found"))
    assert list(out) == list(METRICS)
    assert out["valid"] is False
    assert all(np.isnan(v) for k, v in out.items() if METRICS[k][0] == "float64")
    assert json.loads(out["peak_static_torque_Nm"]) == [None, None, None]
    # a failed plan that still carries waypoints is not scored either
    assert evaluate(pb, Plan(PlanStatus.FAILED, "x", np.stack([pb.start, pb.goal])))["valid"] is False


def test_an_invalid_path_is_not_valid_and_says_where():
    pb = load_scenario("shelf")
    straight = np.stack([pb.start, pb.goal])  # through the board
    out = evaluate(pb, Plan(PlanStatus.EXACT, "x", straight), toppra=False)
    assert out["valid"] is False
    assert out["invalid_reason"].startswith("segment 1 of 1: link ")
    assert "touches obstacle 1 (box), depth" in out["invalid_reason"] and "deg" in out["invalid_reason"]
    heavy = load_scenario("heavy-lift")  # its straight path breaks the torque limits
    out = evaluate(heavy, Plan(PlanStatus.EXACT, "x", np.stack([heavy.start, heavy.goal])), toppra=False)
    assert out["valid"] is False and "over its limit" in out["invalid_reason"] and "N·m" in out["invalid_reason"]


def test_one_link_static_cost_and_geometry_closed_form():
    pb = one_link(cost_step_rad=np.deg2rad(0.05))
    out = evaluate(pb, line_plan(k=7))
    k = k_static()
    exact = k**2 * (F(B) - F(A))  # integral of (k cos q)^2 dq
    assert out["static_cost"] == pytest.approx(exact, rel=1e-6)
    assert out["static_cost_smoothed"] == pytest.approx(exact, rel=1e-6)  # the fit of a line is the line
    assert out["joint_path_length_rad"] == pytest.approx(B - A, rel=1e-12)
    assert out["tip_path_length_m"] == pytest.approx(L * (B - A), rel=1e-6)  # an arc of radius L
    assert json.loads(out["peak_static_torque_Nm"])[0] == pytest.approx(k, rel=1e-9)  # at q = 0
    assert out["static_torque_margin"] == pytest.approx(1 - k / 100.0, rel=1e-9)
    assert out["valid"] is True
    assert out["min_clearance_m"] == np.inf


def test_constant_velocity_rotation_dynamic_cost_closed_form():
    """A trajectory plan rotating at constant speed w: tau = k cos(q), integral dt = k^2 [F] / w."""
    pb = one_link()
    w = 0.8
    T = (B - A) / w
    t = np.linspace(0.0, T, 4001)
    q = (A + w * t)[:, None]
    qd = np.full_like(q, w)
    qdd = np.zeros_like(q)
    traj = Trajectory(t, q, qd, qdd, pb.arm.inverse_dynamics(q, qd, qdd))
    out = evaluate(pb, Plan(PlanStatus.EXACT, "traj", q[::400], trajectory=traj))
    k = k_static()
    assert out["dynamic_cost_N2m2s"] == pytest.approx(k**2 * (F(B) - F(A)) / w, rel=1e-6)
    assert out["static_cost"] == pytest.approx(k**2 * (F(B) - F(A)), rel=1e-5)  # the dense path
    assert out["static_cost_smoothed"] == out["static_cost"]
    assert json.loads(out["peak_dynamic_torque_Nm"])[0] == pytest.approx(k, rel=1e-6)
    assert out["dynamic_torque_margin"] == pytest.approx(1 - k / 100.0, rel=1e-6)
    assert out["jerk_integral_rad2ps5"] == pytest.approx(0.0, abs=1e-12)
    # the time-optimal duration of the same path under |qd| <= 2, |qdd| <= 8 (torque far from binding)
    assert out["min_duration_s"] == pytest.approx((B - A) / 2.0 + 2.0 / 8.0, rel=3e-3)
    assert out["dynamic_duration_s"] == pytest.approx(T, rel=1e-12)  # its own trajectory's


def test_fixed_T_law_dynamic_cost_and_jerk_closed_form_without_gravity():
    """No gravity: tau = I qdd with q = A + (B - A) sigma(t/T), so integral tau^2 dt =
    I^2 (B - A)^2 / T^3 * integral sigma''^2 = 120/7, jerk integral = (B - A)^2 / T^5 * 720.
    (The minimum-jerk law ignores the limits: here T = 1.3 s is shorter than the time-optimal
    duration under |qd| <= 2, |qdd| <= 8, so the ruler scores the path at that duration.)"""
    T = 1.3
    pb = one_link(gravity=0.0, duration_s=T)
    out = evaluate(pb, line_plan(k=5))
    d, inert = B - A, inertia()
    assert out["static_cost"] == 0.0
    assert out["minjerk_dynamic_cost_N2m2s"] == pytest.approx(inert**2 * d**2 * 120 / 7 / T**3, rel=1e-5)
    # trapezoid rule on 801 samples: error h^2/12 [f'] = 7200 / 800^2 of 720, 1.6e-5 relative
    assert out["jerk_integral_rad2ps5"] == pytest.approx(d**2 * 720 / T**5, rel=3e-5)
    t_min = d / 2.0 + 2.0 / 8.0  # trapezoidal speed profile: 2 rad/s cruise, 8 rad/s^2 ramps
    assert out["min_duration_s"] == pytest.approx(t_min, rel=3e-3)
    assert out["feasible_at_T"] is False and out["dynamic_duration_s"] == out["min_duration_s"]
    # the time-optimal timing without gravity: tau = I qdd = +-8 I on the ramps (0.25 s each), 0 between
    assert out["dynamic_cost_N2m2s"] == pytest.approx(2 * 0.25 * (8 * inert) ** 2, rel=3e-3)
    assert json.loads(out["peak_dynamic_torque_Nm"])[0] == pytest.approx(8 * inert, rel=1e-3)
    assert out["timing_verified"] is True and "shorter" in out["timing_reason"]


def test_fixed_T_law_dynamic_cost_with_gravity_matches_quadrature():
    T = 2.0
    pb = one_link(duration_s=T)
    out = evaluate(pb, line_plan())
    d, inert, k = B - A, inertia(), k_static()

    def tau(t):
        r = t / T
        q = A + d * (10 * r**3 - 15 * r**4 + 6 * r**5)
        qdd = d / T**2 * (60 * r - 180 * r**2 + 120 * r**3)
        return inert * qdd + k * np.cos(q)

    exact = quad(lambda t: tau(t) ** 2, 0, T, epsabs=1e-12, epsrel=1e-12)[0]
    assert out["minjerk_dynamic_cost_N2m2s"] == pytest.approx(exact, rel=1e-5)
    # the minimum-jerk law is cheaper only because it breaks the speed limit (peak 15 d / (8 T) > 2
    # rad/s); the ruler's timing at the same T keeps it
    assert 15 * d / (8 * T) > 2.0 * 1.2
    assert out["feasible_at_T"] is True and out["timing_verified"] is True
    assert out["dynamic_duration_s"] == pytest.approx(T, rel=1e-9)
    assert exact < out["dynamic_cost_N2m2s"] < 1.5 * exact


def test_path_through_an_obstacle_is_invalid():
    # a disc in the way of the link sweeping from -90 deg to +60 deg, radius 0.05 m at 0.3 m, 0 deg
    pb = one_link(obstacles=(Circle(center_m=(0.3, 0.0), radius_m=0.05),))
    out = evaluate(pb, line_plan())
    assert out["valid"] is False
    assert out["min_clearance_m"] < 0
    # the same disc mirrored to the left, outside the link's sweep, leaves the path valid
    pb2 = one_link(obstacles=(Circle(center_m=(-0.3, 0.0), radius_m=0.05),))
    out2 = evaluate(pb2, line_plan())
    assert out2["valid"] is True
    assert out2["min_clearance_m"] == pytest.approx(np.hypot(0.3, 0.0) - 0.05, rel=1e-6)


def test_statically_infeasible_path_is_invalid_and_timing_nan_with_a_reason():
    pb = load_scenario("heavy-lift")
    out = evaluate(pb, Plan(PlanStatus.EXACT, "line", np.stack([pb.start, pb.goal])))
    assert out["valid"] is False
    assert out["static_torque_margin"] < 0
    assert np.isnan(out["min_duration_s"]) and np.isnan(out["dynamic_cost_N2m2s"])
    assert out["feasible_at_T"] is False and out["timing_verified"] is False
    assert "N·m" in out["timing_reason"]


def test_smoothed_plan_is_scored_on_raw_and_smoothed_paths():
    pb = load_scenario("thesis-lift")
    raw = np.linspace(pb.start, pb.goal, 30) + np.sin(np.linspace(0, np.pi, 30))[:, None] * [0, 0.5, -0.5]
    assert pb.path_valid(raw)
    plan = Plan(PlanStatus.EXACT, "hand", raw, cost=pb.path_static_cost(raw))
    sm = smooth_plan(pb, plan, control_points=8, order=4)
    assert sm.stats["smoothing"] == "applied"
    out, out_raw = evaluate(pb, sm), evaluate(pb, plan)
    assert out["static_cost"] == pytest.approx(plan.cost, rel=1e-12)
    assert out["static_cost_smoothed"] == pytest.approx(sm.stats["smoothed_cost"], rel=1e-3)
    # the evaluator's own fit of the raw plan (12 control points) is a different, also valid, curve
    assert out_raw["static_cost"] == out["static_cost"]
    assert out_raw["valid"] and out["valid"]
    # the delivered path of the smoothed plan is the dense curve: its length is the curve's
    from dynamics.paths import JointPath
    from planners.smoothing import smoothed_curve

    curve = smoothed_curve(sm)
    assert out["joint_path_length_rad"] == pytest.approx(JointPath(curve).length, rel=1e-5)


def test_static_cost_of_a_dijkstra_plan_equals_its_reported_cost():
    """dijkstra reports the lattice objective, one trapezoid per edge (planners/grid/grid_planners.py);
    the evaluator's ruler subdivides every edge into pieces of at most cost_step_rad. The two agree
    to the trapezoid rule's error (here 6e-4 relative at the 5-degree default), and the evaluator's
    figure is the closer one to the exact closed-form integral."""
    planner = get_planner("dijkstra")
    pb = load_scenario("two-link")
    plan = planner.plan(pb, Budget(time_limit_s=60))
    assert plan.solved, plan.message
    out = evaluate(pb, plan)
    w = plan.waypoints
    assert out["static_cost"] == pb.path_static_cost(w)
    c = pb.static_cost_rate(w)
    one_piece = float(np.sum(0.5 * (c[:-1] + c[1:]) * np.linalg.norm(np.diff(w, axis=0), axis=1)))
    assert plan.cost == pytest.approx(one_piece, rel=1e-9)  # its reported cost is that sum exactly
    assert out["static_cost"] == pytest.approx(plan.cost, rel=2e-3)
    exact = pb.path_static_cost_exact(w)
    assert abs(out["static_cost"] - exact) < abs(plan.cost - exact)
    assert out["valid"] is True

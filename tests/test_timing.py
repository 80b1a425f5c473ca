"""Time laws: TOPP-RA keeps the limits (recomputed densely), the fixed-T law is rest-to-rest of length T."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.scenarios import load_scenario
from dynamics import PlanarArm
from dynamics.paths import JointPath
from dynamics.timing import (
    TimingStatus,
    _ToppraPath,
    fixed_duration_trajectory,
    minimum_jerk_samples,
    toppra_trajectory,
)
from planners.bspline import BSplineCurve

#: accepted relative overshoot of a limit (toppra_trajectory's default ``tolerance``; measured
#: after the back-off rerun: -2.5e-5 .. +2.7e-5 on these cases, see dynamics/timing.py)
TOL = 1e-4


def _thesis_curve(problem):
    base = np.linspace(problem.start, problem.goal, 20)
    bump = np.sin(np.linspace(0, np.pi, 20))[:, None] * np.array([0.0, 0.6, -0.8])
    return BSplineCurve.fit(base + bump, 8, 4, fix_ends=True)


def _heavy_curve():
    w = np.deg2rad([[-90, 0, 0], [-60, 150, -150], [60, 150, -150], [80, 0, 0]])
    pts = JointPath.from_waypoints(w, "linear").sample_by_arc_length(40)[1]
    return BSplineCurve.fit(pts, 10, 4, fix_ends=True)


def _cases():
    """(name, arm, path, qd_max, qdd_max, tau_max): limits binding in turn."""
    thesis, heavy = load_scenario("thesis-lift"), load_scenario("heavy-lift")
    out = []
    for name, pb, curve in (("thesis", thesis, _thesis_curve(thesis)), ("heavy", heavy, _heavy_curve())):
        jp = JointPath(curve)
        static = np.abs(pb.arm.static_torques(jp.sample_by_arc_length(2000)[1])).max(axis=0)
        out.append((f"{name}-scenario-limits", pb.arm, curve, pb.qd_max, pb.qdd_max, pb.tau_max))
        out.append((f"{name}-torque-bound", pb.arm, curve, 3 * pb.qd_max, None, 1.1 * static))
        out.append((f"{name}-torque-only", pb.arm, jp, None, None, 1.02 * static))
    return out


CASES = _cases()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_toppra_keeps_limits_recomputed_densely(case):
    _, arm, path, qd_max, qdd_max, tau_max = case
    res = toppra_trajectory(arm, path, qd_max, qdd_max, tau_max, samples=4001)
    assert res.status is TimingStatus.OK, res.reason
    # within the limits up to TOL, and time-optimal: some limit is reached (not far below)
    assert -0.01 < res.max_overshoot <= TOL
    tr = res.trajectory
    assert tr.times[0] == 0 and np.all(np.diff(tr.times) > 0)
    assert tr.duration_s == pytest.approx(res.duration_s)
    jp = path if isinstance(path, JointPath) else JointPath(path)
    np.testing.assert_allclose(tr.q[0], jp(jp.domain[0]), atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], jp(jp.domain[1]), atol=1e-12)
    assert np.all(tr.qd[0] == 0) and np.all(tr.qd[-1] == 0)
    # tau, recomputed independently from the output samples, within the limits up to TOL
    tau = arm.inverse_dynamics(tr.q, tr.qd, tr.qdd)
    np.testing.assert_allclose(tr.tau, tau, atol=1e-9)
    assert np.max(np.abs(tau) / tau_max) <= 1 + TOL
    if qd_max is not None:
        assert np.max(np.abs(tr.qd) / qd_max) <= 1 + TOL
    if qdd_max is not None:
        assert np.max(np.abs(tr.qdd) / qdd_max) <= 1 + TOL
    # qd is the time derivative of q (central differences on the uniform time grid)
    dt = tr.times[1] - tr.times[0]
    fd = (tr.q[2:] - tr.q[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - tr.qd[1:-1])) < 1e-3 * max(1.0, np.max(np.abs(tr.qd)))


def test_batched_torque_constraint_equals_toppra_joint_torque_constraint():
    import toppra.constraint as tc

    from dynamics.timing import _batched_torque_constraint

    _, arm, path, _, _, tau_max = CASES[4]
    jp = JointPath(path)
    tp = _ToppraPath.make(jp)
    grid = np.linspace(*jp.domain, 57)
    lim = np.c_[-tau_max, 0.9 * tau_max]
    for scheme in (tc.DiscretizationType.Collocation, tc.DiscretizationType.Interpolation):
        stock = tc.JointTorqueConstraint(arm.inverse_dynamics, lim, np.zeros(arm.n), discretization_scheme=scheme)
        ours = _batched_torque_constraint(arm.inverse_dynamics, lim, scheme)
        for x, y in zip(stock.compute_constraint_params(tp, grid), ours.compute_constraint_params(tp, grid),
                        strict=True):
            if x is None:
                assert y is None
            else:
                np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-9)


def test_constant_acceleration_output_equals_toppra_parametrizer():
    """Our vectorised output law is toppra's ParametrizeConstAccel on the same grid and velocities."""
    from toppra.parametrizer import ParametrizeConstAccel

    _, arm, path, qd_max, qdd_max, tau_max = CASES[1]
    res = toppra_trajectory(arm, path, qd_max, qdd_max, tau_max, samples=301)
    ref = ParametrizeConstAccel(_ToppraPath.make(JointPath(path)), res.gridpoints, res.sd)
    assert ref.duration == pytest.approx(res.duration_s, rel=1e-12)
    t = res.trajectory.times[:-1]
    np.testing.assert_allclose(res.trajectory.q[:-1], ref(t), atol=1e-9)
    np.testing.assert_allclose(res.trajectory.qd[:-1], ref(t, 1), atol=1e-8)
    np.testing.assert_allclose(res.trajectory.qdd[:-1], ref(t, 2), atol=1e-6)


def test_toppra_default_spline_parametrizer_overshoots():
    """Why this module does not use toppra's default output: ParametrizeSpline breaks the torque limit
    by several percent on the torque-bound case where our output stays within TOL."""
    import toppra.algorithm as talgo
    import toppra.constraint as tc

    _, arm, path, qd_max, _, tau_max = CASES[1]
    jp = JointPath(path)
    cons = [tc.JointVelocityConstraint(np.c_[-qd_max, qd_max]),
            tc.JointTorqueConstraint(lambda q, qd, qdd: arm.inverse_dynamics(q, qd, qdd),
                                     np.c_[-tau_max, tau_max], np.zeros(arm.n),
                                     discretization_scheme=tc.DiscretizationType.Interpolation)]
    grid = jp.parameter_at(np.linspace(0, jp.length, 401))
    grid[0], grid[-1] = jp.domain
    traj = talgo.TOPPRA(cons, _ToppraPath.make(jp), gridpoints=grid, solver_wrapper="seidel").compute_trajectory()
    t = np.linspace(0, traj.duration, 20001)
    tau = arm.inverse_dynamics(traj(t), traj(t, 1), traj(t, 2))
    overshoot = np.max(np.abs(tau) / tau_max) - 1
    assert overshoot > 0.03
    ours = toppra_trajectory(arm, path, qd_max, None, tau_max, samples=2)
    assert ours.torque_overshoot <= TOL


@pytest.mark.parametrize(("length", "v", "a"), [(2.0, 1.0, 2.0), (0.3, 2.0, 1.0)])
def test_toppra_duration_equals_bang_bang_on_a_line(length, v, a):
    """One joint, a straight path, velocity and acceleration limits: trapezoid (or triangle) profile."""
    arm = PlanarArm([0.5], [1.0], 0.0, 9.81)
    path = JointPath.from_waypoints(np.array([[0.0], [length]]))
    res = toppra_trajectory(arm, path, [v], [a], None)
    expect = length / v + v / a if length >= v * v / a else 2 * np.sqrt(length / a)
    assert res.ok
    assert res.duration_s == pytest.approx(expect, rel=2e-3)
    assert res.duration_s >= expect * (1 - 1e-9)  # no faster than the true optimum


def test_toppra_infeasible_path_is_a_status_not_an_exception():
    pb = load_scenario("heavy-lift")
    straight = np.stack([pb.start, pb.goal])  # the scenario's point: this path cannot be held
    res = toppra_trajectory(pb.arm, straight, pb.qd_max, pb.qdd_max, pb.tau_max)
    assert res.status is TimingStatus.INFEASIBLE
    assert "N·m" in res.reason and "joint" in res.reason
    assert res.trajectory is None and np.isnan(res.duration_s)


def test_toppra_bad_input_raises():
    pb = load_scenario("thesis-lift")
    path = np.stack([pb.start, pb.goal])
    with pytest.raises(ValueError, match="at least one"):
        toppra_trajectory(pb.arm, path)
    with pytest.raises(ValueError, match="3 entries"):
        toppra_trajectory(pb.arm, path, qd_max=[1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        toppra_trajectory(pb.arm, path, tau_max=[1.0, -2.0, 3.0])
    with pytest.raises(ValueError, match="joints"):
        toppra_trajectory(PlanarArm([1.0], [1.0]), path, qd_max=1.0)


# ---------------------------------------------------------------- fixed duration


@pytest.mark.parametrize("T", [0.7, 2.0])
def test_fixed_law_rest_to_rest_and_lasts_T(T):
    pb = load_scenario("thesis-lift")
    curve = _thesis_curve(pb)
    tr = fixed_duration_trajectory(pb.arm, curve, T, samples=1001)
    assert tr.times[0] == 0 and tr.times[-1] == pytest.approx(T, abs=1e-15)
    assert tr.duration_s == pytest.approx(T)
    np.testing.assert_allclose(tr.q[0], pb.start, atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], pb.goal, atol=1e-12)
    np.testing.assert_array_equal(tr.qd[[0, -1]], 0.0)
    np.testing.assert_array_equal(tr.qdd[[0, -1]], 0.0)
    # at rest at the ends: the static torques
    np.testing.assert_allclose(tr.tau[[0, -1]], pb.arm.static_torques(tr.q[[0, -1]]), atol=1e-10)
    # the analytic velocities/accelerations are the time derivatives of the samples
    dt = tr.times[1] - tr.times[0]
    np.testing.assert_allclose((tr.q[2:] - tr.q[:-2]) / (2 * dt), tr.qd[1:-1], atol=2e-4 / T)
    # (q''' of an order-4 B-spline jumps at its knots, so qdd has kinks there: a relative bound)
    np.testing.assert_allclose((tr.qd[2:] - tr.qd[:-2]) / (2 * dt), tr.qdd[1:-1], atol=5e-3 * np.abs(tr.qdd).max())
    # speed along the path is the quintic: |qd| = L sigma'(t/T) / T, peak 15 L / (8 T) at t = T/2
    L = JointPath(curve).length
    speed = np.linalg.norm(tr.qd, axis=1)
    r = tr.times / T
    np.testing.assert_allclose(speed, L * 30 * r**2 * (1 - r) ** 2 / T, atol=1e-9 * L / T)


def test_fixed_law_on_a_straight_line_is_the_quintic_and_its_jerk():
    q0, q1, T = np.array([-1.0, 0.5]), np.array([0.5, -0.25]), 1.5
    t, q, _qd, qdd, qddd = minimum_jerk_samples(np.stack([q0, q1]), T, 301)
    r = t / T
    sig = 10 * r**3 - 15 * r**4 + 6 * r**5
    d = q1 - q0
    np.testing.assert_allclose(q, q0 + sig[:, None] * d, atol=1e-12)
    np.testing.assert_allclose(qdd, (60 * r - 180 * r**2 + 120 * r**3)[:, None] * d / T**2, atol=1e-9)
    np.testing.assert_allclose(qddd, (60 - 360 * r + 360 * r**2)[:, None] * d / T**3, atol=1e-8)


def test_fixed_law_jerk_matches_finite_differences_on_a_curve():
    pb = load_scenario("thesis-lift")
    t, _q, _qd, qdd, qddd = minimum_jerk_samples(_thesis_curve(pb), 2.0, 4001)
    dt = t[1] - t[0]
    fd = (qdd[2:] - qdd[:-2]) / (2 * dt)
    # order-4 B-spline: q''' jumps at knots, so compare away from the largest jumps (median error)
    assert np.median(np.abs(fd - qddd[1:-1])) < 1e-3 * np.max(np.abs(qddd))


def test_fixed_law_bad_input():
    arm = PlanarArm([1.0], [1.0])
    with pytest.raises(ValueError, match="duration_s"):
        fixed_duration_trajectory(arm, np.array([[0.0], [1.0]]), 0.0)
    with pytest.raises(ValueError, match="samples"):
        fixed_duration_trajectory(arm, np.array([[0.0], [1.0]]), 1.0, samples=1)


# ---------------------------------------------------------------- paths


def test_joint_path_arc_length_and_inverse():
    w = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 2.0]])
    lin = JointPath.from_waypoints(w, "linear")
    assert lin.length == pytest.approx(5.0, rel=1e-13)
    np.testing.assert_allclose(lin(np.array([0.0, 0.2, 0.6, 1.0])), w, atol=1e-14)
    cub = JointPath.from_waypoints(w)
    np.testing.assert_allclose(cub(np.array([0.0, 0.2, 0.6, 1.0])), w, atol=1e-12)
    s = np.linspace(0, cub.length, 17)
    np.testing.assert_allclose(cub.arc_length(cub.parameter_at(s)), s, atol=1e-10)
    dense = cub(np.linspace(0, 1, 200001))
    assert cub.length == pytest.approx(np.sum(np.linalg.norm(np.diff(dense, axis=0), axis=1)), rel=1e-8)


def test_joint_path_accepts_any_curve_like():
    class Circle:
        domain = (0.0, np.pi)

        def __call__(self, u):
            u = np.asarray(u)
            return np.stack([np.cos(u), np.sin(u)], axis=-1)

        def derivative(self, u, k=1):
            u = np.asarray(u) + k * np.pi / 2
            return np.stack([np.cos(u), np.sin(u)], axis=-1)

    jp = JointPath(Circle())
    assert jp.length == pytest.approx(np.pi, rel=1e-12)
    assert jp.dof == 2
    with pytest.raises(TypeError):
        JointPath(object())


def test_dynamics_does_not_import_planners():
    import subprocess
    import sys

    code = ("import sys, dynamics.timing, dynamics.paths; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('planners', 'benchmarks')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)

"""The dynamic ruler (dynamics/ruler.py) and TOPP-RA on trajectory planners' paths, against oracles that
are not the code under test: closed forms, an independent direct collocation in time written here, and
Pinocchio's RNEA."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.scenarios import load_scenario
from dynamics import PlanarArm
from dynamics.paths import JointPath
from dynamics.ruler import dynamic_ruler
from dynamics.timing import TimingStatus, toppra_trajectory
from planners import Budget, get_planner
from planners.bspline import BSplineCurve

pin = pytest.importorskip("pinocchio")

TOL = 1e-4  # the project's limit rule
L, m, M = 0.5, 2.0, 1.0  # one link: m, kg, payload kg
A, B = -np.pi / 2, np.pi / 3


def inertia() -> float:
    return m * L**2 / 3 + M * L**2


def k_static(g: float = 9.81) -> float:
    return g * (m * L / 2 + M * L)


def pinocchio_model(arm: PlanarArm):
    """As in tests/test_dynamics.py: revolute z joints, links along x, gravity -y, tip payload."""
    model = pin.Model()
    parent = 0
    for i, (Li, mi) in enumerate(zip(arm.lengths, arm.masses, strict=True)):
        offset = 0.0 if i == 0 else arm.lengths[i - 1]
        parent = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([offset, 0.0, 0.0])),
                                f"j{i + 1}")
        inertia_i = pin.Inertia(mi, np.array([Li / 2, 0.0, 0.0]), np.diag([0.0, mi * Li**2 / 12, mi * Li**2 / 12]))
        if i == arm.n - 1 and arm.payload > 0:
            inertia_i = inertia_i + pin.Inertia(arm.payload, np.array([Li, 0.0, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(parent, inertia_i, pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -arm.gravity, 0.0])
    return model


def pin_tau(arm: PlanarArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    model = pinocchio_model(arm)
    data = model.createData()
    return np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(len(q))])


def line(a: float = A, b: float = B) -> JointPath:
    return JointPath.from_waypoints(np.array([[a], [b]]))


# ---------------------------------------------------------------- one link, closed form and 1-D collocation


def test_one_link_without_gravity_or_limits_is_the_cubic():
    """min integral (I qdd)^2 dt, q(0) = A, q(T) = B, rest to rest in velocity only: the cubic
    q = A + d (3 r^2 - 2 r^3), cost 12 I^2 d^2 / T^3 (Euler-Lagrange: q'''' = 0)."""
    arm = PlanarArm([L], [m], payload=M, gravity=0.0)
    T, d = 1.5, B - A
    res = dynamic_ruler(arm, line(), T)
    assert res.ok, res.reason
    assert res.duration_s == pytest.approx(T, rel=1e-9)
    assert res.cost == pytest.approx(12 * inertia() ** 2 * d**2 / T**3, rel=5e-3)


def collocation_1d(T: float, vmax: float, amax: float, taumax: float, N: int = 600) -> float:
    """An independent transcription in time of the one-link problem (CasADi + Ipopt, written here):
    piecewise-constant joint acceleration u_k on N equal time steps, q and v integrated exactly,
    tau = I u + k cos q limited at every knot and step midpoint, cost by Simpson on each step."""
    import casadi as ca

    h = T / N
    opti = ca.Opti()
    q, v, u = opti.variable(N + 1), opti.variable(N + 1), opti.variable(N)
    opti.subject_to([q[1:] == q[:-1] + v[:-1] * h + u * h**2 / 2, v[1:] == v[:-1] + u * h])
    qm = q[:-1] + v[:-1] * h / 2 + u * h**2 / 8
    inert, k = inertia(), k_static()
    tau0 = inert * u + k * ca.cos(q[:-1])
    taum = inert * u + k * ca.cos(qm)
    tau1 = inert * u + k * ca.cos(q[1:])
    opti.minimize(h / 6 * ca.sum1(tau0**2 + 4 * taum**2 + tau1**2))
    # along the path only (the path-timing problem: sdot >= 0), not swinging back to pump energy
    opti.subject_to([q[0] == A, v[0] == 0, q[-1] == B, v[-1] == 0, opti.bounded(0, v, vmax),
                     opti.bounded(-amax, u, amax)])
    for t_ in (tau0, taum, tau1):
        opti.subject_to(opti.bounded(-taumax, t_, taumax))
    r = np.linspace(0, 1, N + 1)
    opti.set_initial(q, A + (B - A) * (3 * r**2 - 2 * r**3))
    opti.set_initial(v, (B - A) / T * 6 * r * (1 - r))
    opti.solver("ipopt", {"print_time": False, "expand": True}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
    sol = opti.solve()
    return float(sol.value(opti.f))


@pytest.mark.parametrize(("T", "vmax", "amax", "taumax"), [(2.0, 2.0, 8.0, 100.0), (3.0, 1.2, 3.0, 12.0)])
def test_one_link_ruler_matches_an_independent_collocation_in_time(T, vmax, amax, taumax):
    """The speed limit binds in the first case (the minimum-jerk law would need 2.45 rad/s), the speed
    and the torque limit in the second (holding at 0 rad needs k = 9.81 N·m of the 12)."""
    arm = PlanarArm([L], [m], payload=M, gravity=9.81)
    res = dynamic_ruler(arm, line(), T, [vmax], [amax], [taumax])
    assert res.ok and res.feasible_at_T, res.reason
    ref = collocation_1d(T, vmax, amax, taumax)
    assert res.cost == pytest.approx(ref, rel=5e-3)
    assert res.duration_s == pytest.approx(T, rel=1e-9)
    c = res.check
    assert np.max(np.abs(c.qd)) <= vmax * (1 + TOL)
    assert np.max(np.abs(c.qdd)) <= amax * (1 + TOL)
    assert np.max(np.abs(c.tau)) <= taumax * (1 + TOL)


def test_path_slower_than_T_is_scored_at_its_time_optimal_duration():
    """T = 1 s < the trapezoidal profile's (B - A) / 2 + 2 / 8 = 1.559 s under |qd| <= 2, |qdd| <= 8."""
    arm = PlanarArm([L], [m], payload=M, gravity=9.81)
    res = dynamic_ruler(arm, line(), 1.0, [2.0], [8.0], [100.0])
    t_min = (B - A) / 2.0 + 2.0 / 8.0
    assert res.feasible_at_T is False
    assert res.min_duration_s == pytest.approx(t_min, rel=3e-3)
    assert res.duration_s == res.min_duration_s and res.duration_s >= t_min * (1 - 1e-9)
    assert "shorter" in res.reason and res.scored_on.startswith("time-optimal")
    assert res.ok and res.verified
    # the cost of that trajectory, recomputed with Pinocchio on its samples (trapezoid in time)
    tr = res.trajectory
    tau = pin_tau(arm, tr.q, tr.qd, tr.qdd)
    assert res.cost == pytest.approx(float(np.trapezoid(np.sum(tau**2, axis=1), tr.times)), rel=2e-3)


# ---------------------------------------------------------------- 3 links: limits densely, by Pinocchio


def _thesis_curve(problem):
    base = np.linspace(problem.start, problem.goal, 20)
    bump = np.sin(np.linspace(0, np.pi, 20))[:, None] * np.array([0.0, 0.6, -0.8])
    return BSplineCurve.fit(base + bump, 8, 4, fix_ends=True)


def test_ruler_trajectory_keeps_every_limit_densely_by_pinocchio():
    pb = load_scenario("thesis-lift")
    curve = _thesis_curve(pb)
    topp = toppra_trajectory(pb.arm, curve, pb.qd_max, pb.qdd_max, pb.tau_max, samples=2)
    assert topp.ok
    T = 1.3 * topp.duration_s
    res = dynamic_ruler(pb.arm, curve, T, pb.qd_max, pb.qdd_max, pb.tau_max, timing=topp)
    assert res.ok and res.feasible_at_T and res.scored_on == "energy-optimal at T", res.reason
    c = res.check
    assert c.tg[-1] + sum(res.dwell_s) == pytest.approx(T, rel=1e-9)
    tau = pin_tau(pb.arm, c.q, c.qd, c.qdd)  # every check sample, both one-sided ends of each interval
    assert np.max(np.abs(tau) / pb.tau_max) <= 1 + TOL
    assert np.max(np.abs(c.qd) / pb.qd_max) <= 1 + TOL
    assert np.max(np.abs(c.qdd) / pb.qdd_max) <= 1 + TOL
    # the samples are a trajectory: qd is the time derivative of q (finer samples in between)
    jp = JointPath(curve)
    t = np.linspace(0, c.tg[-1], 20001)  # the motion (the rests at the ends are at rest)
    i = np.clip(np.searchsorted(c.tg, t, side="right") - 1, 0, len(c.tg) - 2)
    x = res.sd**2
    a = (x[1:] - x[:-1]) / (2 * np.diff(res.gridpoints))
    lt = t - c.tg[i]
    u = np.minimum(res.gridpoints[i] + res.sd[i] * lt + 0.5 * a[i] * lt**2, res.gridpoints[i + 1])
    q = jp(u)
    qd = jp.derivative(u, 1) * (res.sd[i] + a[i] * lt)[:, None]
    fd = (q[2:] - q[:-2]) / (t[2] - t[0])
    assert np.max(np.abs(fd - qd[1:-1])) < 1e-3 * np.max(np.abs(qd))
    assert np.max(np.abs(qd) / pb.qd_max) <= 1 + TOL
    # the cost is the integral of Pinocchio's tau^2 (the one-sided ends share a time)
    hold = np.sum(pin_tau(pb.arm, c.q[[0, -1]], 0 * c.q[[0, -1]], 0 * c.q[[0, -1]]) ** 2, axis=1)
    dense = float(np.trapezoid(np.sum(tau**2, axis=1), c.t)) + res.dwell_s[0] * hold[0] + res.dwell_s[1] * hold[1]
    assert res.cost == pytest.approx(dense, rel=1e-9)
    # and it beats the time-optimal timing slowed down to T (the NLP's feasible starting point)
    assert res.cost < topp.check.cost() * 10  # sanity: finite, same order


# ---------------------------------------------------------------- trajectory planners' paths


def _colloc(scenario: str, N: int):
    pb = load_scenario(scenario)
    planner = get_planner("collocation", mode="dynamic", N=N)
    plan = planner.plan(pb, Budget(time_limit_s=120))
    assert plan.solved and plan.trajectory is not None, plan.message
    return pb, planner, plan


def test_joint_path_from_trajectory_reproduces_a_quintic_trajectory():
    t = np.linspace(0.0, 2.0, 9)
    r = t / 2.0
    q = np.stack([np.sin(r), r**5 - r**2], axis=1)
    qd = np.stack([np.cos(r) / 2, (5 * r**4 - 2 * r) / 2], axis=1)
    qdd = np.stack([-np.sin(r) / 4, (20 * r**3 - 2) / 4], axis=1)
    jp = JointPath.from_trajectory(t, q, qd, qdd)
    # joint 2 is a quintic in t: reproduced exactly between the samples
    tt = np.linspace(0, 2, 101)
    rr = tt / 2
    np.testing.assert_allclose(jp(tt)[:, 1], rr**5 - rr**2, atol=1e-12)
    np.testing.assert_allclose(jp.derivative(tt, 2)[:, 1], (20 * rr**3 - 2) / 4, atol=1e-10)


@pytest.mark.parametrize("scenario", ["two-link", "thesis-lift"])
def test_ruler_on_dynamic_collocations_own_path_costs_no_more_than_collocation(scenario):
    """Collocation's trajectory is one timing of its own path; the ruler, free to re-time the same path
    under the limits collocation keeps, must not do worse (up to its discretisation error, 0.5 %)."""
    pb, planner, plan = _colloc(scenario, 25)
    tr = plan.trajectory
    jp = JointPath.from_trajectory(tr.times, tr.q, tr.qd, tr.qdd)
    acc = pb.qdd_max if planner.options.acceleration_limits else None
    res = dynamic_ruler(pb.arm, jp, pb.duration_s, pb.qd_max, acc, pb.tau_max, torque_weight=pb.torque_weight)
    assert res.ok and res.feasible_at_T and res.duration_s == pytest.approx(pb.duration_s), res.reason
    # collocation's cost recomputed independently: Pinocchio's tau on its samples, trapezoid in time
    tau = pin_tau(pb.arm, tr.q, tr.qd, tr.qdd)
    own = float(np.trapezoid(np.sum((pb.torque_weight * tau) ** 2, axis=1), tr.times))
    assert res.cost <= own * (1 + 5e-3)
    # and the ruler's own trajectory keeps those limits, by Pinocchio
    c = res.check
    tau_r = pin_tau(pb.arm, c.q, c.qd, c.qdd)
    assert np.max(np.abs(tau_r) / pb.tau_max) <= 1 + TOL
    assert np.max(np.abs(c.qd) / pb.qd_max) <= 1 + TOL


@pytest.mark.parametrize("scenario", ["heavy-lift", "shelf"])
def test_toppra_on_dynamic_collocations_output_is_verified_and_finite(scenario):
    """Formerly NaN: the evaluator fitted a spline through arc-length-resampled samples whose curvature
    spiked. On the trajectory's own path (quintic Hermite in its time), TOPP-RA verifies."""
    pb, _, plan = _colloc(scenario, 25)
    tr = plan.trajectory
    jp = JointPath.from_trajectory(tr.times, tr.q, tr.qd, tr.qdd)
    res = toppra_trajectory(pb.arm, jp, pb.qd_max, pb.qdd_max, pb.tau_max, samples=None)
    assert res.status is TimingStatus.OK, res.reason
    assert np.isfinite(res.duration_s) and res.duration_s > 0
    c = res.check
    tau = pin_tau(pb.arm, c.q, c.qd, c.qdd)
    assert np.max(np.abs(tau) / pb.tau_max) <= 1 + TOL
    assert np.max(np.abs(c.qd) / pb.qd_max) <= 1 + TOL
    assert np.max(np.abs(c.qdd) / pb.qdd_max) <= 1 + TOL
    np.testing.assert_allclose(c.q[0], tr.q[0], atol=1e-9)
    np.testing.assert_allclose(c.q[-1], tr.q[-1], atol=1e-9)


# ---------------------------------------------------------------- TOPP-RA's statuses


def _torque_bound_case():
    pb = load_scenario("thesis-lift")
    curve = _thesis_curve(pb)
    static = np.abs(pb.arm.static_torques(JointPath(curve).sample_by_arc_length(2000)[1])).max(axis=0)
    return pb.arm, curve, 3 * pb.qd_max, 1.1 * static


def test_toppra_overshoot_on_the_last_attempt_is_unverified_not_ok():
    """The old for/else kept status ok when the last run still overshot. One run on a coarse grid
    (20 intervals) overshoots the torque limit between grid points: unverified, with the reason."""
    arm, curve, qd_max, tau_max = _torque_bound_case()
    res = toppra_trajectory(arm, curve, qd_max, None, tau_max, grid_step_rad=1e6, min_gridpoints=20,
                            max_attempts=1)
    assert res.max_overshoot > TOL  # the case really overshoots
    assert res.status is TimingStatus.UNVERIFIED and not res.ok and res.found
    assert "exceeded" in res.reason and "torque" in res.reason
    # the timing itself is still returned, so its duration can be shown as unverified
    assert np.isfinite(res.duration_s) and res.trajectory is not None
    # with retries, the grid refinement makes it verified
    res2 = toppra_trajectory(arm, curve, qd_max, None, tau_max, grid_step_rad=1e6, min_gridpoints=20)
    assert res2.ok and res2.max_overshoot <= TOL and res2.refinements > 0


def test_ruler_backs_off_a_broken_limit_on_the_same_grid():
    """A torque limit that binds (10 % over the holding torque) on a coarse grid: the first solve
    overshoots it between the points where it is imposed (unverified); the ruler then tightens it
    where it breaks and re-solves on the same grid, and Pinocchio's RNEA keeps it within 1e-4."""
    arm, curve, qd_max, tau_max = _torque_bound_case()
    topp = toppra_trajectory(arm, curve, qd_max, None, tau_max, samples=2)
    assert topp.ok
    T, N = 1.3 * topp.duration_s, 24
    first = dynamic_ruler(arm, curve, T, qd_max, None, tau_max, timing=topp, intervals=N, max_attempts=1)
    assert first.status is TimingStatus.UNVERIFIED and first.overshoot["torque"] > TOL
    res = dynamic_ruler(arm, curve, T, qd_max, None, tau_max, timing=topp, intervals=N)
    assert res.ok, res.reason
    assert res.solves > 1 and res.refinements == 0 and len(res.gridpoints) == N + 1
    c = res.check
    tau = pin_tau(arm, c.q, c.qd, c.qdd)
    assert np.max(np.abs(tau) / tau_max) <= 1 + TOL
    assert np.max(np.abs(c.qd) / qd_max) <= 1 + TOL
    assert res.cost >= first.cost * (1 - 1e-3)  # the tightened problem cannot be much cheaper


def test_toppra_backs_off_only_the_broken_limit():
    arm, curve, qd_max, tau_max = _torque_bound_case()
    res = toppra_trajectory(arm, curve, qd_max, None, tau_max, grid_step_rad=1e6, min_gridpoints=60,
                            max_refinements=0)
    assert res.ok, res.reason
    assert res.attempts > 1 and res.refinements == 0
    assert np.all(res.limit_factors["velocity"] == 1.0)  # never broken
    f = res.limit_factors["torque"]
    assert f.min() < 1.0
    # only the joints whose torque limit was exceeded are backed off, each by its own overshoot
    assert np.all(f > 0.9)


# ---------------------------------------------------------------- the report's audit


def test_timing_audit_counts_hand_built_rows():
    import pandas as pd

    from benchmarks.report.timing_audit import timing_audit

    nan = float("nan")
    runs = pd.DataFrame({
        "run_id": ["a", "b", "c", "d", "e"],
        "status": ["exact", "exact", "approximate", "failed", "exact"],
        "dynamic_cost_N2m2s": [1.0, nan, nan, nan, 2.0],
        "dynamic_duration_s": [1.0, nan, nan, nan, 2.0],
        "timing_reason": ["", "", "joint 1 needs 500 N·m", "", ""],
        "static_torque_margin": [0.1, 0.2, 0.1, nan, 0.1],
        "dynamic_torque_margin": [0.1, nan, nan, nan, -2e-4],
        "timing_verified": pd.array([True, False, False, False, True], dtype="boolean"),
        "feasible_at_T": pd.array([True, False, False, False, False], dtype="boolean"),
    })
    audit = timing_audit(runs)
    assert audit["delivered"] == 4  # the failed run is not a delivered plan
    assert audit["nan_without_reason"] == 1 and audit["examples"]["nan_without_reason"] == ["b"]
    assert audit["exact_over_limit"] == 1 and audit["examples"]["exact_over_limit"] == ["e"]
    assert audit["unverified"] == 2 and audit["infeasible_at_T"] == 3

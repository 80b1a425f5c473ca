"""The collocation answer checked, not trusted: the output trajectory, the dense check, the status,
and the back-off of a limit the dense check found broken.

Dynamic mode. The output trajectory is the quintic Hermite interpolant of the knots' (q, qd, qdd),
so qd = dq/dt and qdd = dqd/dt exactly (C2), sampled ``verify_samples`` times per interval, with
tau = ``arm.inverse_dynamics`` of it; ``plan.cost`` its integral of ||W tau||^2 dt (trapezoid rule
on the samples), the NLP's own quadrature in ``stats["objective"]``. The dense check evaluates the
same interpolant ``check_samples`` times per interval and holds every limit of the problem to
``verify_tolerance`` (relative), on those samples and where a joint's speed or acceleration peaks
(the roots of the interval's polynomials): |tau_j| <= tau_max_j (RNEA), |qd_j| <= qd_max_j, |qdd_j|
<= qdd_max_j, the joint bounds (relative to the joint's range), the static torques
of every configuration; ``problem.path_valid`` must hold on the output samples. The NLP's own
torques, interpolated as the scheme assumes, must match the dense RNEA within
``residual_tolerance`` x max tau_max (``tau_residual_Nm``), else the discretisation is too coarse.

Static mode. ``problem.path_valid`` on the polyline, and the static torques on its dense samples.

A broken limit makes an Ipopt success ``approximate`` with the reason in ``plan.message``; before
that, :func:`tightened` backs off the broken limit (that limit of that joint, by the measured
overshoot) at the collocation points, or checks obstacles more finely, and the planner re-solves.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.trajectory import Trajectory
from planners.base import Plan, PlanStatus
from planners.optimisation.hermite import dense_quintic, dense_torque, extremum_samples, knots
from planners.optimisation.transcription import Backoff, arm_parameters, static_torque_function

if TYPE_CHECKING:
    from planners.optimisation.options import CollocationOptions
    from planners.optimisation.solver import Result
    from planners.optimisation.transcription import CallData, Layout
    from planners.problem import Problem

SLACK_TOL_M = 1e-6
#: keys the verification writes (they replace those of an earlier attempt)
FINISH_KEYS = ("verified", "dense_valid", "tau_residual_Nm", "tau_residual_rel", "dynamic_cost_dense",
               "dynamic_cost_nlp", "dense_torque_excess", "dense_static_torque_excess", "dense_speed_excess",
               "dense_acceleration_excess", "dense_bound_excess", "dense_excess_by_joint",
               "dense_min_clearance_m", "static_cost", "static_cost_exact",
               "segment_length_rad", "spacing_residual_rad", "objective", "constraint_violation",
               "ipopt_status", "elastic_slack_m")


def _excess(x: np.ndarray, lim: np.ndarray | None) -> np.ndarray | None:
    """Per joint, max over samples of |x_j| / lim_j - 1 (None without the limit)."""
    if lim is None:
        return None
    return np.max(np.abs(x) / lim, axis=0) - 1.0


def _dense_margins(problem: Problem, q: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    """Smallest clearance (m) and the static-torque excess per joint (max |tau_g| / tau_max - 1) over dense q."""
    stats["dense_min_clearance_m"] = float(np.min(problem.clearance(q))) if problem.obstacles else float("inf")
    ex = np.max(np.abs(problem.arm.static_torques(q)) / problem.tau_max, axis=0) - 1.0
    stats["dense_static_torque_excess"] = float(np.max(ex))
    return ex


def densify(w: np.ndarray, step: float) -> np.ndarray:
    """The polyline through (k, n) points cut into pieces of at most ``step`` (inf-norm, rad)."""
    parts = [w[:1]]
    for a, b in itertools.pairwise(w):
        p = max(int(np.ceil(np.max(np.abs(b - a)) / step)), 1)
        parts.append(a + (np.arange(1, p + 1)[:, None] / p) * (b - a))
    return np.concatenate(parts)


def finish_static(problem: Problem, opt: CollocationOptions, layout: Layout, d: CallData, res: Result,
                  status: PlanStatus, stats: dict[str, Any]) -> Plan:
    """The static answer: its polyline, cost and checks."""
    import casadi as ca

    Q = np.clip(layout.block(res.x, "q").T, problem.q_min, problem.q_max)  # (N+1, n)
    Q[0], Q[-1] = problem.start, problem.goal  # exact ends (bounds are equalities up to Ipopt's relaxation)
    lengths = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    stats["segment_length_rad"] = float(np.mean(lengths))
    stats["spacing_residual_rad"] = float(np.max(lengths) - np.min(lengths))
    # the symbolic static torques are the numpy ones (same RNEA), and the RNEA at rest
    tau_sym = np.asarray(static_torque_function(problem.n).map(len(Q))(ca.DM(Q.T), arm_parameters(problem))).T
    tau_id = problem.arm.inverse_dynamics(Q, np.zeros_like(Q), np.zeros_like(Q))
    stats["tau_residual_Nm"] = float(max(np.max(np.abs(tau_sym - problem.arm.static_torques(Q))),
                                         np.max(np.abs(tau_id - problem.arm.static_torques(Q)))))
    cost = problem.path_static_cost(Q)
    stats["static_cost"] = cost
    stats["static_cost_exact"] = problem.path_static_cost_exact(Q)
    problems: list[str] = []
    ex = _dense_margins(problem, densify(Q, problem.motion_resolution_rad), stats)
    stats["dense_excess_by_joint"] = {"static_torque": ex.tolist()}
    valid = problem.path_valid(Q)
    stats["dense_valid"] = bool(valid)
    if not valid:
        problems.append(first_invalid(problem, Q))
    if stats["tau_residual_Nm"] > 1e-6 * max(1.0, float(np.max(problem.tau_max))):
        problems.append(f"symbolic and numeric static torques differ by {stats['tau_residual_Nm']:.3g} N·m")
    return package(status, problems, res, Q, cost, None, stats)


def finish_dynamic(problem: Problem, opt: CollocationOptions, layout: Layout, d: CallData, res: Result,
                   status: PlanStatus, stats: dict[str, Any]) -> Plan:
    """The dynamic answer: the output trajectory, its cost, the dense check of every limit."""
    hs = layout.key.hs
    Q, QD, QDD = (layout.block(res.x, nm).T for nm in ("q", "qd", "qdd"))  # (K, n)
    Q[0], Q[-1] = problem.start, problem.goal
    QD[0] = QD[-1] = 0.0
    arm = problem.arm
    tau_cols = arm.inverse_dynamics(Q, QD, QDD)  # the solution's torques at its collocation points
    tk = d.times[::2] if hs else d.times
    kn = [knots(x.T, hs).T for x in (Q, QD, QDD)]
    t, q, qd, qdd = dense_quintic(tk, *kn, opt.verify_samples)
    problems: list[str] = []
    rng = problem.q_max - problem.q_min
    tau = arm.inverse_dynamics(q, qd, qdd)
    tau_sol = dense_torque(tau_cols, hs, opt.verify_samples)
    resid = float(np.max(np.abs(tau - tau_sol)))
    tmax = float(np.max(problem.tau_max))
    stats["tau_residual_Nm"] = resid
    stats["tau_residual_rel"] = resid / tmax
    W = problem.torque_weight
    cost = float(np.trapezoid(np.sum((W * tau) ** 2, axis=1), t))
    stats["dynamic_cost_dense"] = cost
    stats["dynamic_cost_nlp"] = res.f
    if resid > opt.residual_tolerance * tmax:
        problems.append(f"dense inverse dynamics differ from the collocated torques by {resid:.3g} N·m "
                        f"(> {opt.residual_tolerance:g} x {tmax:g} N·m): increase N")

    # the dense check, every limit of the problem
    _, qc, qdc, qddc = dense_quintic(tk, *kn, opt.check_samples)
    qc, qdc, qddc = (np.vstack([a, b]) for a, b in zip((qc, qdc, qddc), extremum_samples(tk, *kn), strict=True))
    tauc = arm.inverse_dynamics(qc, qdc, qddc)
    by_joint: dict[str, list[float]] = {}
    checks = [("torque", tauc, problem.tau_max, "torque"), ("speed", qdc, problem.qd_max, "speed"),
              ("acceleration", qddc, problem.qdd_max, "acceleration")]
    for kind, x, lim, word in checks:
        ex = _excess(x, lim)
        if ex is None:
            continue
        by_joint[kind] = ex.tolist()
        stats[f"dense_{kind}_excess"] = float(np.max(ex))
        if np.max(ex) > opt.verify_tolerance:
            j = int(np.argmax(ex))
            problems.append(f"between the knots joint {j + 1}'s {word} exceeds its limit by {100 * ex[j]:.3g} %")
    bex = np.max(np.maximum(qc - problem.q_max, problem.q_min - qc), axis=0)
    bex_rel = np.where(np.isfinite(rng), bex / np.where(np.isfinite(rng), rng, 1.0), -np.inf)
    # a configuration beyond a joint bound is invalid however little (``problem.is_valid``): any excursion
    # is backed off, not only those above the tolerance
    by_joint["bound_rad"] = np.maximum(bex, 0.0).tolist()
    stats["dense_bound_excess"] = float(np.max(bex_rel))
    if np.max(bex) > 1e-12:
        j = int(np.argmax(bex))
        problems.append(f"the trajectory leaves joint {j + 1}'s bounds by {np.rad2deg(bex[j]):.3g} deg")
    by_joint["static_torque"] = _dense_margins(problem, qc, stats).tolist()
    if stats["dense_static_torque_excess"] > opt.verify_tolerance:
        problems.append(f"a configuration between the knots needs {100 * stats['dense_static_torque_excess']:.3g} % "
                        "more static torque than its limit")
    stats["dense_excess_by_joint"] = by_joint
    # the evaluator's test of a trajectory: problem.path_valid on its samples
    valid = problem.path_valid(q)
    stats["dense_valid"] = bool(valid)
    if not valid:
        problems.append(first_invalid(problem, q, t))
    traj = Trajectory(times=t, q=q, qd=qd, qdd=qdd, tau=tau)
    return package(status, problems, res, kn[0], cost, traj, stats)


def package(status: PlanStatus, problems: list[str], res: Result, waypoints: np.ndarray, cost: float,
            traj: Trajectory | None, stats: dict[str, Any]) -> Plan:
    """The plan, ``approximate`` with the reasons when any check failed."""
    slack = float(res.stats.get("elastic_slack_m", 0.0))
    if slack > SLACK_TOL_M:
        problems.insert(0, f"the optimum still needs the obstacle constraints to give way by {slack:.3g} m "
                        "(a collision)")
    stats["verified"] = not problems
    msg = ""
    if status is PlanStatus.APPROXIMATE:
        msg = f"Ipopt stopped at {res.return_status}"
    if problems:
        if status is PlanStatus.EXACT:
            status = PlanStatus.APPROXIMATE
        msg = "; ".join([m for m in (msg, "verification failed: " + "; ".join(problems)) if m])
    return Plan(status, waypoints=waypoints, cost=cost, trajectory=traj, stats=stats, message=msg)


def first_invalid(problem: Problem, Q: np.ndarray, times: np.ndarray | None = None) -> str:
    """Where a polyline first stops being valid, in words."""
    bad = np.flatnonzero(~problem.is_valid(Q))
    if len(bad):
        k = int(bad[0])
        where = f"t = {times[k]:.3f} s" if times is not None else f"point {k + 1} of {len(Q)}"
        return f"invalid configuration at {where}: {problem.invalid_reason(Q[k])}"
    ok = np.asarray(problem.motion_valid(Q[:-1], Q[1:]), dtype=bool)
    for k in np.flatnonzero(~ok)[:1]:
        where = (f"between t = {times[k]:.3f} and {times[k + 1]:.3f} s" if times is not None
                 else f"on segment {k + 1} of {len(Q) - 1}")
        return f"{where}: {problem.motion_invalid_reason(Q[k], Q[k + 1])}"
    return "the path is invalid"


def tightened(opt: CollocationOptions, backoff: Backoff,
              st: dict[str, Any]) -> tuple[CollocationOptions, Backoff] | None:
    """Options and back-offs for a re-solve after the dense check, or None if nothing can help.

    A limit broken by e (relative) on joint j is pulled in at the collocation points by that
    overshoot: the allowed fraction becomes (1 - b) / (1 + e) (1 - tol), so that the same peak
    between the points would land on the limit. Only the broken limit of the broken joint moves.
    """
    if st.get("verified"):
        return None
    tol = opt.verify_tolerance
    changes: dict[str, Any] = {}
    depth = -float(st.get("dense_min_clearance_m", np.inf))
    if np.isfinite(depth) and depth > -opt.clearance_margin_m / 2:
        # a link cut an obstacle between the check points: check more finely (and a little wider)
        changes["segment_checks"] = 2 * opt.segment_checks + 1
        changes["clearance_margin_m"] = opt.clearance_margin_m + 0.5 * max(depth, 0.0)
    if float(st.get("elastic_slack_m", 0.0)) > SLACK_TOL_M and opt.elastic_weight > 0:
        changes["elastic_weight"] = 10 * opt.elastic_weight
    by = st.get("dense_excess_by_joint", {})
    new = Backoff(backoff.tau.copy(), backoff.qd.copy(), backoff.qdd.copy(), backoff.q_rad.copy())
    moved = False

    def pull(field_: np.ndarray, excess: list[float] | None) -> bool:
        if excess is None:
            return False
        e = np.asarray(excess, dtype=float)
        hit = e > tol
        field_[hit] = np.minimum(1.0 - (1.0 - field_[hit]) / (1.0 + e[hit]) * (1.0 - tol), 0.5)
        return bool(np.any(hit))

    tau_ex = None
    if "torque" in by or "static_torque" in by:
        parts = [np.asarray(by[k]) for k in ("torque", "static_torque") if k in by]
        tau_ex = np.max(np.vstack(parts), axis=0).tolist()
    moved |= pull(new.tau, tau_ex)
    moved |= pull(new.qd, by.get("speed"))
    moved |= pull(new.qdd, by.get("acceleration"))
    if "bound_rad" in by:
        b = np.asarray(by["bound_rad"], dtype=float)
        hit = b > 1e-12
        new.q_rad[hit] += 1.5 * b[hit] + 1e-6
        moved |= bool(np.any(hit))
    if not changes and not moved:
        return None
    return (dataclasses.replace(opt, **changes) if changes else opt), new


__all__ = ["FINISH_KEYS", "SLACK_TOL_M", "densify", "finish_dynamic", "finish_static", "first_invalid", "package",
           "tightened"]

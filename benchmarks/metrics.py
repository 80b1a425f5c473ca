"""One evaluator for every plan: the numbers the benchmark compares.

``METRICS`` is the single declaration of the evaluator's output (name -> dtype, unit,
meaning); the runner's table schema and the README's column list are built from it.
:func:`evaluate` computes them, the same way for every planner (STYLE.md habit 4: a
planner's own cost is never the compared number). See :func:`evaluate` for which path
(delivered, raw, executed) each metric reads.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.paths import JointPath
from dynamics.ruler import RulerResult, dynamic_ruler
from dynamics.timing import minimum_jerk_samples
from planners.smoothing import fit_smooth_path, resample_polyline, smoothed_curve

if TYPE_CHECKING:
    from planners.base import Plan
    from planners.problem import Problem

# name -> (dtype, unit, description). dtype is a pandas dtype string; "str" columns hold
# JSON lists (one value per joint).
METRICS: dict[str, tuple[str, str, str]] = {
    "valid": ("boolean", "", "delivered path certified valid (problem.path_valid: every straight segment "
                             "proved inside bounds, collision-free and within static torque limits)"),
    "invalid_reason": ("str", "", "why the delivered path is not certified valid: segment, link, obstacle, depth "
                                  "and configuration in degrees, or joint and torque excess ('' when valid)"),
    "static_cost": ("float64", "(N·m)^2·rad",
                    "static objective of the raw path (before smoothing; trajectory planners: their dense "
                    "samples), problem.path_static_cost (subdivided trapezoid)"),
    "static_cost_smoothed": ("float64", "(N·m)^2·rad",
                             "static objective of the executed path: the planner's or the evaluator's checked "
                             "B-spline fit (kept_raw: a C2 spline through the raw path)"),
    "dynamic_cost_N2m2s": ("float64", "(N·m)^2·s",
                           "integral of tau^T tau dt under the dynamic ruler: the timing of the executed path "
                           "that minimises integral ||W tau||^2 dt at the scenario's T (at min_duration_s "
                           "when T is shorter) under every limit, verified densely (trajectory planners: "
                           "their own trajectory, tau recomputed by the RNEA)"),
    "dynamic_duration_s": ("float64", "s", "the duration dynamic_cost_N2m2s was scored at: T, or min_duration_s "
                                           "when T < min_duration_s (trajectory planners: their own)"),
    "feasible_at_T": ("boolean", "", "the executed path has a timing of duration T within every limit "
                                     "(min_duration_s <= T)"),
    "ruler_dynamic_cost_N2m2s": ("float64", "(N·m)^2·s",
                                 "the dynamic ruler on the executed path (= dynamic_cost_N2m2s for path "
                                 "planners; trajectory planners: their path re-timed, a cross-check)"),
    "minjerk_dynamic_cost_N2m2s": ("float64", "(N·m)^2·s",
                                   "integral of tau^T tau dt under the quintic minimum-jerk law of duration T "
                                   "along the executed path: a law that ignores every limit, not a ruler "
                                   "(nan for trajectory planners)"),
    "peak_static_torque_Nm": ("str", "N·m", "per joint, max |static torque| along the delivered path (JSON list)"),
    "peak_dynamic_torque_Nm": ("str", "N·m", "per joint, max |tau| along the ruler's trajectory (trajectory "
                                             "planners: their own) (JSON list)"),
    "static_torque_margin": ("float64", "", "min over delivered path and joints of 1 - |tau_static_j| / tau_max_j"),
    "dynamic_torque_margin": ("float64", "", "min over the ruler's trajectory (trajectory planners: their own) of "
                                             "1 - |tau_j| / tau_max_j"),
    "min_duration_s": ("float64", "s", "time-optimal (TOPP-RA) duration of the executed path under the "
                                       "velocity, acceleration and torque limits, checked densely (nan: "
                                       "infeasible, see timing_reason); formerly toppra_duration_s"),
    "timing_verified": ("boolean", "", "the ruler's timing and the TOPP-RA timing both keep every limit within "
                                       "1e-4 relative on the dense RNEA check"),
    "timing_reason": ("str", "", "why a timing figure is nan or unverified, or scored at min_duration_s "
                                 "('' when all is well)"),
    "joint_path_length_rad": ("float64", "rad", "joint-space arc length of the delivered path"),
    "tip_path_length_m": ("float64", "m", "end-effector path length along the delivered path"),
    "jerk_integral_rad2ps5": ("float64", "rad^2/s^5", "integral of ||dddq||^2 dt under the minimum-jerk law of "
                                                      "duration T (trajectory planners: their own trajectory)"),
    "min_clearance_m": ("float64", "m", "smallest arm-obstacle distance along the delivered path (inf: no "
                                        "obstacles)"),
    "optimality_gap": ("float64", "", "static_cost / best known static cost for the problem - 1 (runner)"),
}

#: the metrics that hold a JSON list with one value per joint
JOINT_METRICS: tuple[str, ...] = ("peak_static_torque_Nm", "peak_dynamic_torque_Nm")


# ====================================================================== the evaluator

#: B-spline settings the evaluator uses for plans that were not smoothed by their planner.
EVAL_SMOOTH: dict[str, int] = {"control_points": 12, "order": 4, "max_refits": 3}
#: samples of the fixed-T law (evenly spaced in time).
FIXED_SAMPLES = 801


def evaluate(
    problem: Problem,
    plan: Plan,
    *,
    smooth: dict[str, int] | None = None,
    fixed_samples: int = FIXED_SAMPLES,
    toppra: bool = True,
) -> dict[str, Any]:
    """Score one plan; the same function for every planner.

    Args:
        problem: the problem the plan solves.
        plan: any :class:`planners.base.Plan`.
        smooth: B-spline settings for plans their planner did not smooth (default
            :data:`EVAL_SMOOTH`).
        fixed_samples: samples of the fixed-T law.
        toppra: compute ``min_duration_s`` by TOPP-RA (with the ruler, the slowest metrics, ~0.3-1 s).
            False: the ruler solves at T without it (``timing_verified`` is then False).

    Returns:
        a dict with exactly the keys of :data:`METRICS`, in that order. ``optimality_gap`` is
        nan (the runner fills it in). A plan that is not solved, or has neither waypoints nor
        a trajectory, gives ``valid = False`` and nan everywhere (per-joint lists of nulls).

    Which path each metric reads:

    - the *delivered path*: ``plan.waypoints`` (after the planner's own smoothing, if any),
      or the samples ``plan.trajectory.q`` of a trajectory planner. ``valid``,
      ``joint_path_length_rad``, ``tip_path_length_m``, ``min_clearance_m``,
      ``peak_static_torque_Nm`` and ``static_torque_margin`` are measured on it, densified so
      that no two points are more than ``min(cost_step_rad, motion_resolution_rad)`` apart;
      ``valid`` is ``problem.path_valid`` (the certified motion check on every segment, not
      samples) and ``invalid_reason`` its ``problem.path_invalid_reason``.
    - the *raw path*: ``stats["raw_waypoints"]`` when the planner smoothed, else the delivered
      path. ``static_cost`` = ``problem.path_static_cost(raw path)`` (the planner's objective).
    - the *executed path*: a trajectory planner's own path (the quintic Hermite of its samples in
      its own time, :meth:`dynamics.paths.JointPath.from_trajectory`, so its curvature is the
      trajectory's); otherwise the planner's B-spline, or the evaluator's own checked B-spline fit
      of the raw path (:func:`planners.smoothing.fit_smooth_path` with ``smooth``); when no fit is
      valid (kept_raw), a C2 cubic spline through the raw path resampled densely in arc length (it
      follows the polyline, corners and all). ``static_cost_smoothed`` is its static cost.
    - the *timing*: the dynamic ruler (:func:`dynamics.ruler.dynamic_ruler`) on the executed path
      under the problem's velocity, acceleration and torque limits, duration T and torque weights
      gives ``ruler_dynamic_cost_N2m2s``, ``dynamic_duration_s``, ``feasible_at_T``,
      ``min_duration_s`` (TOPP-RA), ``timing_verified`` and ``timing_reason``; for a path
      planner also ``dynamic_cost_N2m2s``, ``peak_dynamic_torque_Nm`` and
      ``dynamic_torque_margin`` (over the ruler's dense check samples). A trajectory planner is
      scored on its own trajectory for those three (tau recomputed with ``arm.inverse_dynamics``)
      and for ``dynamic_duration_s``.
    - ``minjerk_dynamic_cost_N2m2s`` and ``jerk_integral_rad2ps5``: the quintic minimum-jerk law of
      duration T in arc length along the executed path (:func:`dynamics.timing.minimum_jerk_samples`,
      analytic jerk), a law that ignores the limits; a trajectory planner's jerk is its own (finite
      differences of qdd).

    Integrals over time use the trapezoid rule on the samples.
    """
    out = _empty(problem.n)
    traj = plan.trajectory
    if not plan.status.solved or (plan.waypoints is None and traj is None):
        return out
    if traj is not None:
        delivered = np.asarray(traj.q, dtype=float)
    else:
        delivered = np.asarray(plan.waypoints, dtype=float)
    if delivered.ndim != 2 or delivered.shape[1] != problem.n or len(delivered) < 1:
        raise ValueError(f"plan path must be (k, {problem.n}), got {delivered.shape}")
    raw = plan.stats.get("raw_waypoints")
    raw = delivered if raw is None or traj is not None else np.asarray(raw, dtype=float)

    # ---- geometry of the delivered path
    step = min(problem.cost_step_rad, problem.motion_resolution_rad)
    dense = densify(delivered, step)
    out["valid"] = bool(problem.path_valid(delivered))
    out["invalid_reason"] = "" if out["valid"] else problem.path_invalid_reason(delivered)
    out["static_cost"] = problem.path_static_cost(raw) if len(raw) > 1 else 0.0
    out["joint_path_length_rad"] = float(np.sum(np.linalg.norm(np.diff(delivered, axis=0), axis=1)))
    tip = problem.arm.tip(dense)
    out["tip_path_length_m"] = float(np.sum(np.linalg.norm(np.diff(tip, axis=0), axis=1)))
    out["min_clearance_m"] = float(np.min(problem.clearance(dense))) if problem.obstacles else float("inf")
    tau_s = np.abs(problem.arm.static_torques(dense))
    out["peak_static_torque_Nm"] = _json_list(tau_s.max(axis=0))
    out["static_torque_margin"] = float(np.min(1.0 - tau_s / problem.tau_max))

    # ---- dynamics along the executed path
    arm, T = problem.arm, problem.duration_s
    exec_path = None
    own_feasible = False
    if traj is not None:
        t, q, qd, qdd = (np.asarray(getattr(traj, k), dtype=float) for k in ("times", "q", "qd", "qdd"))
        t, q, qd, qdd = _unique_times(t, q, qd, qdd)
        tau = arm.inverse_dynamics(q, qd, qdd)
        # the planner's own timing, checked here (tau by the RNEA on its samples): within every
        # limit at the scenario's T, it is itself a feasible timing of its path at T
        own_feasible = len(t) > 1 and abs(float(t[-1] - t[0]) - T) <= 1e-6 * T and _within_limits(
            problem, qd, qdd, tau)
        jerk = np.gradient(qdd, t, axis=0) if len(t) > 2 else np.zeros_like(qdd)
        out["static_cost_smoothed"] = out["static_cost"]
        _dynamic_metrics(out, problem, t, tau)
        if len(t) > 1:
            out["dynamic_duration_s"] = float(t[-1] - t[0])
            out["jerk_integral_rad2ps5"] = float(np.trapezoid(np.sum(jerk * jerk, axis=1), t))
        if len(t) > 1 and np.linalg.norm(q[-1] - q[0]) + out["joint_path_length_rad"] > 0:
            # the trajectory's own path, parameterised by its time (quintic Hermite of its samples)
            try:
                exec_path = JointPath.from_trajectory(t, q, qd, qdd)
            except ValueError:
                exec_path = None
    else:
        exec_path = executed_path(problem, plan, raw, smooth or EVAL_SMOOTH, step)
        if exec_path is None:  # a path of one point, or all points equal: no motion
            out["static_cost_smoothed"] = 0.0
            return out
        samples = exec_path.sample_by_arc_length(max(2, int(np.ceil(exec_path.length / step)) + 1))[1]
        out["static_cost_smoothed"] = problem.path_static_cost(samples)
        try:
            t, q, qd, qdd, qddd = minimum_jerk_samples(exec_path, T, fixed_samples)
        except ValueError:
            pass  # a cusp: the fixed-T law is undefined, leave nan
        else:
            tau = arm.inverse_dynamics(q, qd, qdd)
            out["minjerk_dynamic_cost_N2m2s"] = float(np.trapezoid(np.sum(tau * tau, axis=1), t))
            out["jerk_integral_rad2ps5"] = float(np.trapezoid(np.sum(qddd * qddd, axis=1), t))

    if exec_path is None or exec_path.length == 0:
        out["timing_reason"] = "no motion to time"
        return out
    res = ruler(problem, exec_path, time_optimal=toppra)
    out["ruler_dynamic_cost_N2m2s"] = res.cost_unweighted if res.found else float("nan")
    out["min_duration_s"] = res.min_duration_s
    out["feasible_at_T"] = bool(res.feasible_at_T or own_feasible)
    if own_feasible and not out["min_duration_s"] <= T:
        # TOPP-RA's verified timing is an upper bound of the minimum; the planner's own, checked, is lower
        out["min_duration_s"] = float(t[-1] - t[0])
    out["timing_verified"] = bool(res.verified and res.min_duration_verified)
    out["timing_reason"] = _one_line(res.reason) if res.reason else (
        "" if out["timing_verified"] else "TOPP-RA not run (toppra=False)" if not toppra else "")
    if own_feasible and not res.feasible_at_T:
        out["timing_reason"] = "; ".join(m for m in (out["timing_reason"], (
            "the planner's own timing keeps every limit at T (checked on its samples), so the path is "
            "feasible at T: the ruler's time-optimal grid is conservative on it")) if m)
    if traj is None and res.found:
        out["dynamic_cost_N2m2s"] = res.cost_unweighted
        out["dynamic_duration_s"] = res.duration_s
        tr = res.trajectory
        _dynamic_metrics(out, problem, tr.times, tr.tau, cost=False)
    return out


def _within_limits(problem: Problem, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray, rtol: float = 1e-4) -> bool:
    """Every sample within the torque, speed and acceleration limits, 1e-4 relative (the rule of ``exact``)."""
    ok = bool(np.all(np.abs(tau) <= problem.tau_max * (1 + rtol)))
    if problem.qd_max is not None:
        ok &= bool(np.all(np.abs(qd) <= problem.qd_max * (1 + rtol)))
    if problem.qdd_max is not None:
        ok &= bool(np.all(np.abs(qdd) <= problem.qdd_max * (1 + rtol)))
    return ok


def ruler(problem: Problem, path: JointPath, time_optimal: bool = True) -> RulerResult:
    """The dynamic ruler (:func:`dynamics.ruler.dynamic_ruler`) on a path under the problem's limits,
    duration and torque weights."""
    return dynamic_ruler(problem.arm, path, problem.duration_s, problem.qd_max, problem.qdd_max,
                         problem.tau_max, torque_weight=problem.torque_weight, time_optimal=time_optimal)


def densify(waypoints: np.ndarray, step: float) -> np.ndarray:
    """The polyline through (k, n) waypoints with every segment cut into pieces of at most ``step``
    (2-norm, rad); waypoints are kept. (m, n)."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) < 2:
        return w.copy()
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    pieces = np.maximum(np.ceil(seg / step), 1).astype(int)
    parts = [w[:1]]
    for a, b, p in zip(w[:-1], w[1:], pieces, strict=True):
        r = np.arange(1, p + 1)[:, None] / p
        parts.append(a + r * (b - a))
    return np.concatenate(parts)


def executed_path(problem: Problem, plan: Plan, raw: np.ndarray, smooth: dict[str, int],
                  step: float) -> JointPath | None:
    """The smooth path the evaluator times: the plan's own B-spline, else a checked fit of the raw
    waypoints ``raw`` (k, n) rad, else the raw polyline made C2; None for fewer than two points."""
    curve = smoothed_curve(plan)
    if curve is None:
        distinct = raw[np.concatenate([[True], np.linalg.norm(np.diff(raw, axis=0), axis=1) > 0])]
        if len(distinct) < 2:
            return None
        res = fit_smooth_path(problem, distinct, **smooth)
        curve = res.curve
        if curve is None:  # kept_raw: the raw polyline, made C2
            length = float(np.sum(np.linalg.norm(np.diff(distinct, axis=0), axis=1)))
            m = max(len(distinct), min(4000, int(np.ceil(length / step)) + 1))
            return JointPath.from_waypoints(resample_polyline(distinct, m), "cubic")
    return JointPath(curve)


def _dynamic_metrics(out: dict[str, Any], problem: Problem, t: np.ndarray, tau: np.ndarray,
                     cost: bool = True) -> None:
    if len(t) < 2:
        return
    if cost:
        out["dynamic_cost_N2m2s"] = float(np.trapezoid(np.sum(tau * tau, axis=1), t))
    out["peak_dynamic_torque_Nm"] = _json_list(np.abs(tau).max(axis=0))
    out["dynamic_torque_margin"] = float(np.min(1.0 - np.abs(tau) / problem.tau_max))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _unique_times(t: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    keep = np.concatenate([[True], np.diff(t) > 0])
    return (t[keep], *(a[keep] for a in arrays))


def _json_list(values: np.ndarray) -> str:
    return json.dumps([float(v) if np.isfinite(v) else None for v in np.asarray(values, dtype=float)])


def _empty(n: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, (dtype, _, _) in METRICS.items():
        if name == "invalid_reason":
            out[name] = ""
        elif dtype == "boolean":
            out[name] = False
        elif name in JOINT_METRICS:
            out[name] = json.dumps([None] * n)
        elif dtype == "str":
            out[name] = ""
        else:
            out[name] = float("nan")
    return out

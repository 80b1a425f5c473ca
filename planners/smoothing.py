"""B-spline smoothing of a planner's waypoints (thesis sec. 2.3), checked against the problem.

:func:`smooth_plan` is what ``Planner.plan`` calls when a planner's ``smooth`` option is set,
e.g. ``get_planner("dijkstra", smooth={"control_points": 12, "order": 4})``:

1. fit an order-k B-spline with n control points to the waypoints (chord-length least squares,
   eqs 2-42 .. 2-47, with the end control points pinned to the start and goal so that the
   smoothed path still joins them); when the path has fewer waypoints than n, or they are so
   unevenly spaced that the fit is rank deficient, the fit is made to the polyline resampled
   evenly in arc length instead. Control points outside the joint
   box are clipped into it: the curve stays in their convex hull, hence inside the bounds
   (paths along a joint limit, common for torque-optimal lifts, are otherwise overshot);
2. sample the curve densely (no more than ``min(cost_step_rad, motion_resolution_rad)`` of
   joint arc length apart): these samples, joined by straight chords, are the delivered path,
   and ``problem.path_valid`` certifies every chord (joint bounds, static torque limits,
   collisions; the certified check of :mod:`planners.problem.motion`, not sampling);
3. if it is invalid, refit with twice as many control points (up to ``max_refits`` times);
   a tighter fit follows the raw path more closely, so it inherits its clearance;
4. if no fit is valid, keep the raw path.

``plan.stats["smoothing"]`` says which happened: ``"applied"``, ``"refit:<n>"`` (valid with n
control points) or ``"kept_raw"``; a smoothed plan's waypoints are the dense curve samples, the
raw ones are kept in ``stats["raw_waypoints"]`` and the curve in ``stats["bspline_control_points"]``
and ``stats["bspline_order"]`` (``BSplineCurve(control_points, order)`` rebuilds it).
``plan.cost`` stays the planner's own figure for the raw path; ``stats["smoothed_cost"]`` is
``problem.path_static_cost`` of the smoothed samples.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.paths import JointPath
from planners.bspline import BSplineCurve
from planners.plan import Plan, PlannerOptionError

if TYPE_CHECKING:
    from planners.problem import Problem

__all__ = ["SmoothingResult", "dense_samples", "fit_smooth_path", "resample_polyline", "smooth_plan", "smoothed_curve"]

DEFAULT_CONTROL_POINTS = 12
DEFAULT_ORDER = 4
MAX_DENSE_SAMPLES = 20000


@dataclass
class SmoothingResult:
    """Outcome of :func:`fit_smooth_path`.

    Attributes:
        status: "applied", "refit:<n>" or "kept_raw".
        curve: the accepted curve (None when kept_raw).
        samples: (m, n) dense samples of the accepted curve, evenly spaced in arc length (None
            when kept_raw).
        attempts: (control points, valid) of every fit tried.
        reason: why the last fit was rejected (kept_raw), in words.
        last_curve: the last curve tried, valid or not (None if no fit could be made).
    """

    status: str
    curve: BSplineCurve | None = None
    samples: np.ndarray | None = None
    attempts: list[tuple[int, bool]] = field(default_factory=list)
    reason: str = ""
    last_curve: BSplineCurve | None = None

    @property
    def applied(self) -> bool:
        return self.curve is not None


def resample_polyline(waypoints: np.ndarray, m: int) -> np.ndarray:
    """m points evenly spaced in joint arc length along the polyline through (k, n) waypoints."""
    w = np.asarray(waypoints, dtype=float)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(w[:1], m, axis=0)
    target = np.linspace(0.0, s[-1], int(m))
    return np.stack([np.interp(target, s, w[:, j]) for j in range(w.shape[1])], axis=1)


def dense_samples(problem: Problem, curve: Any) -> np.ndarray:
    """Samples of a curve evenly spaced in joint arc length, at most
    ``min(cost_step_rad, motion_resolution_rad)`` apart; (m, n), first and last exact."""
    jp = JointPath(curve)
    step = min(problem.cost_step_rad, problem.motion_resolution_rad)
    m = int(np.clip(np.ceil(jp.length / step) + 1, 2, MAX_DENSE_SAMPLES))
    return jp.sample_by_arc_length(m)[1]


def _check_settings(control_points: Any, order: Any) -> tuple[int, int]:
    try:
        n, k = int(control_points), int(order)
    except (TypeError, ValueError) as exc:
        raise PlannerOptionError(f"smooth: control_points and order must be integers ({exc})") from exc
    if not 2 < k < n:
        raise PlannerOptionError(
            f"smooth: the B-spline fit needs 2 < order < control_points (thesis eq. 2-42); "
            f"got order {k}, control_points {n}"
        )
    return n, k


def fit_smooth_path(
    problem: Problem,
    waypoints: np.ndarray,
    control_points: int = DEFAULT_CONTROL_POINTS,
    order: int = DEFAULT_ORDER,
    max_refits: int = 3,
) -> SmoothingResult:
    """Fit, check densely, refit with more control points; see the module docstring.

    Args:
        problem: supplies validity (``path_valid``) and the sampling steps.
        waypoints: (k, n) raw path, start first and goal last, rad.
        control_points: n of the first fit; refits double it.
        order: k (2 < k < n).
        max_refits: how many times to double the control points after an invalid fit.

    Returns:
        a :class:`SmoothingResult`.
    """
    n0, k = _check_settings(control_points, order)
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[1] != problem.n:
        raise ValueError(f"waypoints must be (k, {problem.n}), got {w.shape}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 0]) if len(w) > 1 else [True]
    w = w[keep]
    res = SmoothingResult(status="kept_raw")
    if len(w) < 2:
        res.reason = "the path has fewer than two distinct waypoints"
        return res
    for attempt in range(int(max_refits) + 1):
        n = n0 * 2**attempt
        try:
            curve = BSplineCurve.fit(w if len(w) >= n else resample_polyline(w, 2 * n), n, k, fix_ends=True)
        except ValueError:
            # waypoints so unevenly spaced that a knot span gets no data: fit the polyline resampled
            # evenly in arc length instead (uniform chord-length parameters, never rank deficient)
            try:
                curve = BSplineCurve.fit(resample_polyline(w, 2 * n), n, k, fix_ends=True)
            except ValueError as exc:
                res.attempts.append((n, False))
                res.reason = f"fit with {n} control points failed: {exc}"
                continue
        ctrl = curve.control_points
        inside = np.clip(ctrl, problem.q_min, problem.q_max)
        if np.any(inside != ctrl):
            # the curve lies in the convex hull of its control points, so control points inside
            # the (convex) joint box keep the whole curve inside it; a raw path that runs along a
            # joint limit would otherwise be overshot by the least-squares fit
            fit_info = curve.fit_info
            curve = BSplineCurve(inside, k, curve.knots)
            curve.fit_info = fit_info
        samples = dense_samples(problem, curve)
        valid = problem.path_valid(samples)
        res.attempts.append((n, valid))
        res.last_curve = curve
        if valid:
            res.status = "applied" if attempt == 0 else f"refit:{n}"
            res.curve, res.samples, res.reason = curve, samples, ""
            return res
        res.reason = f"smoothed path with {n} control points is invalid: {problem.path_invalid_reason(samples)}"
    return res


def smooth_plan(
    problem: Problem,
    plan: Plan,
    control_points: int = DEFAULT_CONTROL_POINTS,
    order: int = DEFAULT_ORDER,
    max_refits: int = 3,
    **unknown: Any,
) -> Plan:
    """A copy of ``plan`` with its waypoints replaced by a checked B-spline fit (or kept raw).

    Args:
        problem: the problem the plan solves.
        plan: a solved plan with waypoints (others are returned unchanged).
        control_points, order, max_refits: see :func:`fit_smooth_path`.

    Returns:
        the new plan; ``stats["smoothing"]`` is "applied", "refit:<n>" or "kept_raw".

    Raises:
        PlannerOptionError: unknown settings, or not 2 < order < control_points.
    """
    if unknown:
        raise PlannerOptionError(
            f"unknown smooth setting(s) {', '.join(sorted(unknown))}; valid: control_points, order, max_refits"
        )
    _check_settings(control_points, order)
    if not plan.solved or plan.waypoints is None or plan.trajectory is not None:
        return plan
    raw = np.asarray(plan.waypoints, dtype=float)
    res = fit_smooth_path(problem, raw, control_points, order, max_refits)
    stats = dict(plan.stats)
    stats["smoothing"] = res.status
    stats["smoothing_attempts"] = [list(a) for a in res.attempts]
    out = dataclasses.replace(plan, stats=stats)
    if res.applied:
        assert res.curve is not None and res.samples is not None
        out.waypoints = res.samples
        stats["raw_waypoints"] = raw
        stats["bspline_control_points"] = res.curve.control_points
        stats["bspline_order"] = res.curve.order
        stats["smoothed_cost"] = problem.path_static_cost(res.samples)
    else:
        stats["smoothing_reason"] = res.reason
    return out


def smoothed_curve(plan: Plan) -> BSplineCurve | None:
    """The B-spline a smoothed plan carries in its stats, or None."""
    ctrl = plan.stats.get("bspline_control_points")
    order = plan.stats.get("bspline_order")
    if ctrl is None or order is None:
        return None
    return BSplineCurve(np.asarray(ctrl, dtype=float), int(order))

"""Time laws along a geometric joint path: TOPP-RA time-optimal, and a fixed-duration smooth law.

Both return a :class:`dynamics.trajectory.Trajectory` (times, q, qd, qdd, and tau recomputed by
the arm's own inverse dynamics) for a rest-to-rest motion along a path given as a
:class:`dynamics.paths.JointPath`, any curve with ``__call__(u)`` and ``derivative(u, k)``
(e.g. ``planners.bspline.BSplineCurve``), or (k, n) waypoints (a cubic spline through them).

**TOPP-RA** (:func:`toppra_trajectory`, the ``toppra`` package): the time-optimal path
parameterisation under joint velocity, acceleration and torque limits, the torque constraint
fed by ``arm.inverse_dynamics`` through ``toppra.constraint.JointTorqueConstraint`` (a subclass
that evaluates its coefficients in one batched call instead of one call per grid point).
TOPP-RA enforces the limits only at its grid points; what happens between them depends on how
the output trajectory is built. Measured on the shipped scenarios (thesis-lift and heavy-lift,
a curved B-spline path each) with torque-bound limits (tau_max = 1.1 and 1.3 x the largest static
torque along the path, velocity limits loose), max over 40 001 time samples of |tau_j| / tau_max_j - 1,
grid of N intervals evenly spaced in arc length:

======================================  ==============  ==============  ==============
output parametriser / discretisation     N = 100         N = 400         N = 1000
======================================  ==============  ==============  ==============
ParametrizeSpline (toppra's default)     +2.5 .. +31 %   +7 .. +19 %     +9 .. +21 %
ParametrizeConstAccel, Collocation       +7 .. +35 %     +1.8 .. +7.8 %  +0.7 .. +3.0 %
ParametrizeConstAccel, Interpolation     +0.13 .. +2.3 % +0.14 .. +0.32 % +0.01 %
this module (+ one back-off rerun)       -2.9e-5 .. +2.7e-5 (any limit), N = 346 and 922
======================================  ==============  ==============  ==============

The cubic-spline output does not converge (it re-times the grid with a spline whose
accelerations are not the ones TOPP-RA chose); the constant-acceleration output with the
Interpolation discretisation (every constraint enforced at both ends of each grid interval)
converges as O(1/N^2). So this module uses the constant-acceleration law of
``toppra.parametrizer.ParametrizeConstAccel`` (evaluated here, vectorised), the Interpolation
scheme for the acceleration and torque constraints, a grid evenly spaced in joint arc length
(``grid_step_rad``, at least ``min_gridpoints``), recomputes tau, qd and qdd on
``check_per_interval`` points inside every grid interval (both one-sided ends included), and,
when a limit is still exceeded by more than ``tolerance``, re-runs TOPP-RA with the limits
scaled down by the measured overshoot (at most ``max_attempts`` runs). The result reports the
remaining overshoot of each limit (``TimingResult.torque_overshoot`` etc.: max over the
samples of |x_j| / x_max_j - 1; <= 0 means within the limits).

**Fixed duration** (:func:`fixed_duration_trajectory`): the quintic minimum-jerk law
s(t) = L (10 r^3 - 15 r^4 + 6 r^5), r = t / T, in joint arc length s, so every path of the
same length is traversed in the same time T, starting and ending at rest (zero velocity and
acceleration), for equal-time comparison with direct collocation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from dynamics.arm import PlanarArm
from dynamics.paths import JointPath, as_joint_path
from dynamics.trajectory import Trajectory

__all__ = [
    "DenseCheck",
    "TimingResult",
    "TimingStatus",
    "arc_length_grid",
    "dense_check",
    "fixed_duration_trajectory",
    "minimum_jerk_samples",
    "toppra_trajectory",
]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ fixed duration


def _min_jerk(r: np.ndarray) -> tuple[np.ndarray, ...]:
    """sigma(r) = 10 r^3 - 15 r^4 + 6 r^5 and its first three derivatives."""
    return (
        r**3 * (10 - 15 * r + 6 * r**2),
        30 * r**2 * (1 - r) ** 2,
        60 * r * (1 - r) * (1 - 2 * r),
        60 - 360 * r + 360 * r**2,
    )


def minimum_jerk_samples(
    path: Any, duration_s: float, samples: int = 401
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Kinematics of the minimum-jerk law in arc length along a path, with jerk.

    Args:
        path: a :class:`JointPath`, a curve with ``__call__``/``derivative``, or (k, n) waypoints.
        duration_s: T, s (> 0).
        samples: number of samples, evenly spaced in time, first at 0 and last at T (>= 2).

    Returns:
        times (m,) s; q (m, n) rad; qd (m, n) rad/s; qdd (m, n) rad/s^2; qddd (m, n) rad/s^3,
        all analytic (chain rule through u(s): du/ds = 1/|q'|, and its derivatives).
    """
    jp = as_joint_path(path)
    T = float(duration_s)
    if not (T > 0 and np.isfinite(T)):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s!r}")
    m = int(samples)
    if m < 2:
        raise ValueError(f"samples must be >= 2, got {samples!r}")
    t = np.linspace(0.0, T, m)
    n = jp.dof
    L = jp.length
    if L == 0:
        q = np.repeat(jp(np.array([jp.domain[0]])), m, axis=0)
        z = np.zeros((m, n))
        return t, q, z, z.copy(), z.copy()
    sig, sig1, sig2, sig3 = _min_jerk(t / T)
    s, sd, sdd, sddd = L * sig, L * sig1 / T, L * sig2 / T**2, L * sig3 / T**3
    u = jp.parameter_at(s)
    u[0], u[-1] = jp.domain
    q = jp(u)
    d1, d2, d3 = jp.derivative(u, 1), jp.derivative(u, 2), jp.derivative(u, 3)
    sp2 = np.sum(d1 * d1, axis=-1)
    sp = np.sqrt(sp2)
    if np.any(sp < 1e-9 * max(L, 1.0)):
        raise ValueError("the path has a point where q'(u) = 0 (a cusp): arc length cannot parameterise it")
    dot12 = np.sum(d1 * d2, axis=-1)
    # u as a function of s: u1 = du/ds, u2 = d2u/ds2, u3 = d3u/ds3
    u1 = 1.0 / sp
    u2 = -dot12 / sp2**2
    g1 = -(np.sum(d2 * d2, axis=-1) + np.sum(d1 * d3, axis=-1)) / sp2**2 + 4 * dot12**2 / sp2**3
    u3 = g1 * u1
    # u as a function of t
    ud = u1 * sd
    udd = u2 * sd**2 + u1 * sdd
    uddd = u3 * sd**3 + 3 * u2 * sd * sdd + u1 * sddd
    qd = d1 * ud[:, None]
    qdd = d2 * (ud**2)[:, None] + d1 * udd[:, None]
    qddd = d3 * (ud**3)[:, None] + 3 * d2 * (ud * udd)[:, None] + d1 * uddd[:, None]
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0
    return t, q, qd, qdd, qddd


def fixed_duration_trajectory(arm: PlanarArm, path: Any, duration_s: float, samples: int = 401) -> Trajectory:
    """Rest-to-rest trajectory of duration T along a path: quintic minimum jerk in arc length.

    Args:
        arm: the arm (tau comes from ``arm.inverse_dynamics``).
        path: a :class:`JointPath`, a curve with ``__call__``/``derivative``, or (k, n) waypoints.
        duration_s: T, s.
        samples: number of samples evenly spaced in time (>= 2), first at 0 and last at T.

    Returns:
        the :class:`Trajectory`; qd and qdd are zero at both ends, times[-1] = T.
    """
    t, q, qd, qdd, _ = minimum_jerk_samples(path, duration_s, samples)
    if q.shape[1] != arm.n:
        raise ValueError(f"path has {q.shape[1]} joints but the arm has {arm.n}")
    return Trajectory(times=t, q=q, qd=qd, qdd=qdd, tau=arm.inverse_dynamics(q, qd, qdd))


# ------------------------------------------------------------------ TOPP-RA


class TimingStatus(StrEnum):
    """Outcome of a time parameterisation."""

    OK = "ok"
    INFEASIBLE = "infeasible"  # no rest-to-rest motion along this path within the limits
    FAILED = "failed"  # the solver failed for a numerical reason
    UNVERIFIED = "unverified"  # a timing was found, but the dense check finds a limit exceeded by > tolerance

    def __str__(self) -> str:
        return self.value


class StatusFlags:
    """``ok`` and ``found`` of a timing result with a ``status`` (:class:`TimingStatus`)."""

    status: TimingStatus

    @property
    def ok(self) -> bool:
        """Verified: found, and every limit holds on the dense check within the tolerance."""
        return self.status is TimingStatus.OK

    @property
    def found(self) -> bool:
        """A timing exists (ok or unverified): ``duration_s`` and ``trajectory`` are set."""
        return self.status in (TimingStatus.OK, TimingStatus.UNVERIFIED)


@dataclass
class TimingResult(StatusFlags):
    """A TOPP-RA time parameterisation and how well it keeps the limits.

    Attributes:
        status: see :class:`TimingStatus`.
        reason: why, when not ``ok``.
        trajectory: the timed trajectory (None unless ok).
        duration_s: its duration, s (nan unless ok).
        torque_overshoot: max over dense samples and joints of |tau_j| / tau_max_j - 1
            (<= 0: within the limits; nan without a torque limit or unless ok).
        velocity_overshoot: same for |qd_j| / qd_max_j.
        acceleration_overshoot: same for |qdd_j| / qdd_max_j.
        limit_scale: smallest factor applied to a limit inside TOPP-RA in the accepted run (1 = none).
        limit_factors: per limit ("velocity", "acceleration", "torque") the (n,) factors given to
            TOPP-RA in the accepted run: only the joints whose limit the dense check found broken are
            backed off.
        attempts: number of TOPP-RA runs.
        refinements: number of times the grid was refined where the dense check found an overshoot.
        gridpoints: (N + 1,) path parameters u of the TOPP-RA grid.
        sd: (N + 1,) path velocities du/dt at the grid points (constant du2/dt2 in between).
        check: the dense check of the accepted run (:class:`DenseCheck`).
    """

    status: TimingStatus
    reason: str = ""
    trajectory: Trajectory | None = None
    duration_s: float = float("nan")
    torque_overshoot: float = float("nan")
    velocity_overshoot: float = float("nan")
    acceleration_overshoot: float = float("nan")
    limit_scale: float = 1.0
    attempts: int = 0
    refinements: int = 0
    limit_factors: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    gridpoints: np.ndarray | None = field(default=None, repr=False)
    sd: np.ndarray | None = field(default=None, repr=False)
    check: DenseCheck | None = field(default=None, repr=False)


    @property
    def max_overshoot(self) -> float:
        """The largest of the three overshoots (nan-aware; nan when none applies)."""
        v = [x for x in (self.torque_overshoot, self.velocity_overshoot, self.acceleration_overshoot)
             if np.isfinite(x)]
        return max(v) if v else float("nan")


def _limit(x: Any, n: int, name: str) -> np.ndarray | None:
    if x is None:
        return None
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries (one per joint), got {arr.size}")
    if not np.all(arr > 0):
        raise ValueError(f"{name} must be positive, got {arr.tolist()}")
    if np.all(np.isinf(arr)):
        return None
    return arr


class _ToppraPath:
    """Our JointPath seen as a ``toppra.interpolator.AbstractGeometricPath`` (built lazily)."""

    @staticmethod
    def make(jp: JointPath) -> Any:
        from toppra.interpolator import AbstractGeometricPath

        class Adapter(AbstractGeometricPath):
            def __call__(self, path_positions: Any, order: int = 0) -> np.ndarray:
                return jp(path_positions) if order == 0 else jp.derivative(path_positions, order)

            @property
            def dof(self) -> int:
                return jp.dof

            @property
            def path_interval(self) -> np.ndarray:
                return np.array(jp.domain, dtype=float)

        return Adapter()


def _batched_torque_constraint(inv_dyn: Any, tau_lim: np.ndarray, discretization: Any) -> Any:
    """toppra's ``JointTorqueConstraint`` with its coefficients computed in one batched call.

    The stock ``compute_constraint_params`` calls ``inv_dyn`` once per grid point (three
    Python-level calls per point, ~80 % of a run); ``arm.inverse_dynamics`` is batched, so this
    subclass evaluates the same a(s) = tau(q, 0, q') - c, b(s) = tau(q, q', q'') - c,
    c(s) = tau(q, 0, 0) on all grid points at once (tested equal to the stock class).
    """
    from toppra.constraint import DiscretizationType, JointTorqueConstraint
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

    class BatchedJointTorqueConstraint(JointTorqueConstraint):
        def compute_constraint_params(self, path: Any, gridpoints: np.ndarray) -> tuple:
            if path.dof != self.get_dof():
                raise ValueError(f"constraint dof {self.get_dof()} != path dof {path.dof}")
            p, ps, pss = path.eval(gridpoints), path.evald(gridpoints), path.evaldd(gridpoints)
            zero = np.zeros_like(p)
            c = np.asarray(self.inv_dyn(p, zero, zero), dtype=float)
            a = np.asarray(self.inv_dyn(p, zero, ps), dtype=float) - c
            b = np.asarray(self.inv_dyn(p, ps, pss), dtype=float) - c
            c = c + self.fs_coef * np.sign(ps)
            dof = path.dof
            F = np.vstack([np.eye(dof), -np.eye(dof)])
            g = np.concatenate([self.tau_lim[:, 1], -self.tau_lim[:, 0]])
            if self.discretization_type == DiscretizationType.Collocation:
                return a, b, c, F, g, None, None
            return canlinear_colloc_to_interpolate(a, b, c, F, g, None, None, gridpoints, identical=True)

    return BatchedJointTorqueConstraint(inv_dyn, tau_lim, np.zeros(len(tau_lim)), discretization_scheme=discretization)


def _const_accel_samples(
    jp: JointPath, grid: np.ndarray, sd: np.ndarray, per_interval: int
) -> tuple[np.ndarray, ...]:
    """Samples of the constant-acceleration law on each grid interval, both ends included.

    Returns t, u, ud, udd (each (N * (per_interval + 1),)), and the grid times (N + 1,).
    """
    x = sd**2
    ds = np.diff(grid)
    a = (x[1:] - x[:-1]) / (2 * ds)  # du2/dt2 on each interval
    vsum = sd[:-1] + sd[1:]
    if np.any(vsum <= 0):
        raise FloatingPointError("TOPP-RA returned a zero path velocity over a whole grid interval")
    dt = 2 * ds / vsum
    tg = np.concatenate([[0.0], np.cumsum(dt)])
    r = np.linspace(0.0, 1.0, per_interval + 1)
    tau = dt[:, None] * r[None, :]  # local time
    u = grid[:-1, None] + sd[:-1, None] * tau + 0.5 * a[:, None] * tau**2
    ud = sd[:-1, None] + a[:, None] * tau
    udd = np.broadcast_to(a[:, None], tau.shape)
    t = tg[:-1, None] + tau
    u = np.minimum(u, grid[1:, None])  # round-off at the right end of each interval
    return t.reshape(-1), u.reshape(-1), ud.reshape(-1), np.array(udd).reshape(-1), tg


def _joint_kinematics(jp: JointPath, u: np.ndarray, ud: np.ndarray, udd: np.ndarray) -> tuple[np.ndarray, ...]:
    d1, d2 = jp.derivative(u, 1), jp.derivative(u, 2)
    q = jp(u)
    qd = d1 * ud[:, None]
    qdd = d2 * (ud**2)[:, None] + d1 * udd[:, None]
    return q, qd, qdd


def _overshoot(x: np.ndarray, lim: np.ndarray | None) -> float:
    if lim is None:
        return float("nan")
    return float(np.max(np.abs(x) / lim) - 1.0)



LIMIT_NAMES = ("velocity", "acceleration", "torque")


@dataclass
class DenseCheck:
    """Dense samples of a constant-path-acceleration timing and how well they keep the limits.

    The law: on grid interval i, the path parameter u has the constant second derivative
    (sd_{i+1}^2 - sd_i^2) / (2 (u_{i+1} - u_i)) (toppra's ``ParametrizeConstAccel``; also the
    dynamic ruler's law). Samples: ``per_interval + 1`` per interval, both one-sided ends included
    (qdd and tau jump at grid points, where the path acceleration changes).

    Attributes:
        t, u, ud, udd: (N (per_interval + 1),) time s, path parameter, du/dt, d2u/dt2.
        q, qd, qdd, tau: (same, n) rad, rad/s, rad/s^2, N·m (tau by ``arm.inverse_dynamics``).
        tg: (N + 1,) times of the grid points, s; ``tg[-1]`` is the duration.
        overshoot: limit name -> max over samples and joints of |x_j| / x_max_j - 1 (nan: no limit).
        joint_overshoot: limit name -> (n,) the same per joint (None: no limit).
        bad_intervals: (N,) True where a sample exceeds some limit by more than the tolerance.
    """

    t: np.ndarray
    u: np.ndarray
    ud: np.ndarray
    udd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    tg: np.ndarray
    overshoot: dict[str, float]
    joint_overshoot: dict[str, np.ndarray | None]
    bad_intervals: np.ndarray

    @property
    def max_overshoot(self) -> float:
        v = [x for x in self.overshoot.values() if np.isfinite(x)]
        return max(v) if v else float("nan")

    def cost(self, weight: np.ndarray | None = None) -> float:
        """Integral of sum_j (w_j tau_j)^2 dt over the samples (trapezoid; the one-sided ends of each
        interval share a time, so the jumps of tau at grid points cost nothing), (N·m)^2·s."""
        w = np.ones(self.tau.shape[1]) if weight is None else np.asarray(weight, dtype=float)
        return float(np.trapezoid(np.sum((w * self.tau) ** 2, axis=1), self.t))

    def trajectory(self) -> Trajectory:
        """The samples as a :class:`Trajectory` (each interval's right end dropped, the last kept, so
        that times increase strictly; qd = 0 exactly at a rest end)."""
        per = len(self.t) // (len(self.tg) - 1)
        keep = np.ones(len(self.t), dtype=bool)
        keep[np.arange(per - 1, len(self.t) - 1, per)] = False
        tr = Trajectory(times=self.t[keep], q=self.q[keep], qd=self.qd[keep].copy(), qdd=self.qdd[keep],
                        tau=self.tau[keep])
        return tr


def dense_check(arm: PlanarArm, jp: JointPath, grid: np.ndarray, sd: np.ndarray, per_interval: int,
                limits: dict[str, np.ndarray | None], tolerance: float) -> DenseCheck:
    """Sample the constant-acceleration law on (grid, sd) densely and measure every limit.

    Args:
        arm: the arm (tau by its RNEA).
        jp: the path.
        grid: (N + 1,) increasing path parameters u.
        sd: (N + 1,) du/dt at the grid points (>= 0, sd_i + sd_{i+1} > 0).
        per_interval: samples inside each interval (plus its two ends).
        limits: {"velocity", "acceleration", "torque"} -> (n,) limit or None.
        tolerance: relative overshoot above which an interval counts as bad.

    Raises:
        FloatingPointError: a zero path velocity over a whole interval.
    """
    t, u, ud, udd, tg = _const_accel_samples(jp, grid, sd, per_interval)
    q, qd, qdd = _joint_kinematics(jp, u, ud, udd)
    tau = arm.inverse_dynamics(q, qd, qdd)
    values = {"velocity": qd, "acceleration": qdd, "torque": tau}
    N = len(grid) - 1
    bad = np.zeros(N, dtype=bool)
    over: dict[str, float] = {}
    joint: dict[str, np.ndarray | None] = {}
    for name in LIMIT_NAMES:
        lim = limits.get(name)
        if lim is None:
            over[name], joint[name] = float("nan"), None
            continue
        r = np.abs(values[name]) / lim - 1.0  # (samples, n)
        joint[name] = r.max(axis=0)
        over[name] = float(r.max())
        bad |= (r.max(axis=1) > tolerance).reshape(N, per_interval + 1).any(axis=1)
    return DenseCheck(t, u, ud, udd, q, qd, qdd, tau, tg, over, joint, bad)


def refine_grid(grid: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """The grid with every bad interval (and its neighbours) cut in two; (N + 1,) -> (N + 1 + added,)."""
    b = np.asarray(bad, dtype=bool).copy()
    b[1:] |= bad[:-1]
    b[:-1] |= bad[1:]
    mids = 0.5 * (grid[:-1] + grid[1:])[b]
    return np.sort(np.concatenate([grid, mids]))


def toppra_trajectory(
    arm: PlanarArm,
    path: Any,
    qd_max: Any = None,
    qdd_max: Any = None,
    tau_max: Any = None,
    *,
    grid_step_rad: float = 0.01,
    min_gridpoints: int = 200,
    max_gridpoints: int = 4000,
    check_per_interval: int = 8,
    tolerance: float = 1e-4,
    max_attempts: int = 6,
    max_refinements: int = 3,
    samples: int | None = 501,
    solver_wrapper: str = "seidel",
) -> TimingResult:
    """Time-optimal rest-to-rest trajectory along a path under joint limits (TOPP-RA).

    Args:
        arm: the arm; ``arm.inverse_dynamics`` feeds the torque constraint.
        path: a :class:`JointPath`, a curve with ``__call__``/``derivative``, or (k, n) waypoints.
        qd_max: |qd_j| <= qd_max_j, rad/s, shape (n,) (or a scalar), None for no limit.
        qdd_max: |qdd_j| <= qdd_max_j, rad/s^2, None for no limit.
        tau_max: |tau_j| <= tau_max_j, N·m, None for no limit.
        grid_step_rad: largest joint arc length between TOPP-RA grid points, rad.
        min_gridpoints, max_gridpoints: bounds on the number of grid intervals N.
        check_per_interval: dense check samples per grid interval (plus its two ends).
        tolerance: accepted relative overshoot of any limit in the dense check. Above it, the grid
            intervals where the check found the overshoot (and their neighbours) are cut in two and
            TOPP-RA runs again (at most ``max_refinements`` times, while the grid stays within
            ``max_gridpoints``); after that, only the broken limits are backed off (each joint's limit
            by its own measured overshoot) and TOPP-RA runs again.
        max_attempts: largest number of TOPP-RA runs. When the last still overshoots, the status is
            ``unverified`` and the reason says by how much (never ``ok``).
        max_refinements: largest number of grid refinements.
        samples: number of output samples, evenly spaced in time (None: every check sample).
        solver_wrapper: toppra's LP solver ("seidel", or "qpoases"/"ecos" if installed).

    Returns:
        a :class:`TimingResult`. An infeasible path (a configuration whose static torque is
        over the limit, or a TOPP-RA failure) gives status ``infeasible``/``failed`` and a
        reason, never an exception. Malformed arguments raise ``ValueError``.
    """
    jp = as_joint_path(path)
    n = arm.n
    if jp.dof != n:
        raise ValueError(f"path has {jp.dof} joints but the arm has {n}")
    vlim, alim, tlim = _limit(qd_max, n, "qd_max"), _limit(qdd_max, n, "qdd_max"), _limit(tau_max, n, "tau_max")
    if vlim is None and alim is None and tlim is None:
        raise ValueError("toppra_trajectory needs at least one of qd_max, qdd_max, tau_max")
    if not (grid_step_rad > 0 and check_per_interval >= 1 and max_attempts >= 1 and tolerance >= 0
            and max_refinements >= 0):
        raise ValueError("grid_step_rad > 0, check_per_interval >= 1, max_attempts >= 1, tolerance >= 0, "
                         "max_refinements >= 0 required")
    if jp.length == 0:
        q = jp(np.array([jp.domain[0], jp.domain[0]]))
        z = np.zeros_like(q)
        tr = Trajectory(times=np.zeros(2), q=q, qd=z, qdd=z.copy(), tau=arm.inverse_dynamics(q, z, z))
        return TimingResult(TimingStatus.OK, "zero-length path", tr, 0.0, attempts=0)

    N = int(np.clip(np.ceil(jp.length / grid_step_rad), min_gridpoints, max_gridpoints))
    grid = arc_length_grid(jp, N, max_points=max_gridpoints)
    if grid is None:
        return TimingResult(TimingStatus.FAILED, "could not place an increasing TOPP-RA grid on the path")

    # a path through a configuration that cannot even be held still is infeasible at any speed
    if tlim is not None:
        reason = static_infeasibility(arm, jp, grid, tlim)
        if reason:
            return TimingResult(TimingStatus.INFEASIBLE, reason)

    try:
        import toppra.algorithm as talgo
        import toppra.constraint as tc
    except ImportError as exc:  # pragma: no cover - toppra is a dependency
        return TimingResult(TimingStatus.FAILED, f"toppra is not available ({exc}); pip install toppra")
    logging.getLogger("toppra").setLevel(max(logging.getLogger("toppra").level, logging.ERROR))
    tpath = _ToppraPath.make(jp)

    def inv_dyn(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return arm.inverse_dynamics(q, qd, qdd)

    limits = {"velocity": vlim, "acceleration": alim, "torque": tlim}
    factors = {k: np.ones(n) for k, v in limits.items() if v is not None}
    refinements = 0
    result: TimingResult | None = None
    chk: DenseCheck | None = None
    for attempt in range(1, max_attempts + 1):
        scaled = {k: limits[k] * f for k, f in factors.items()}
        scale = float(min(f.min() for f in factors.values()))
        cons: list[Any] = []
        if vlim is not None:
            cons.append(tc.JointVelocityConstraint(np.c_[-scaled["velocity"], scaled["velocity"]]))
        if alim is not None:
            a = scaled["acceleration"]
            cons.append(tc.JointAccelerationConstraint(
                np.c_[-a, a], discretization_scheme=tc.DiscretizationType.Interpolation))
        if tlim is not None:
            cons.append(_batched_torque_constraint(inv_dyn, np.c_[-scaled["torque"], scaled["torque"]],
                                                   tc.DiscretizationType.Interpolation))
        failure = None
        try:
            inst = talgo.TOPPRA(cons, tpath, gridpoints=grid, solver_wrapper=solver_wrapper,
                                parametrizer="ParametrizeConstAccel")
            inst.compute_parameterization(0.0, 0.0)
            data = inst.problem_data
            code = data.return_code
            sd = None if data.sd_vec is None else np.asarray(data.sd_vec, dtype=float)
        except Exception as exc:  # toppra raises assorted errors on degenerate input
            failure = TimingResult(TimingStatus.FAILED, f"toppra raised {type(exc).__name__}: {exc}",
                                   attempts=attempt, limit_scale=scale)
        else:
            if sd is None or not np.all(np.isfinite(sd)) or getattr(code, "name", "") != "Ok":
                status = TimingStatus.INFEASIBLE if getattr(code, "name", "") == "FailUncontrollable" else \
                    TimingStatus.FAILED
                failure = TimingResult(status, f"toppra: {getattr(code, 'value', code)}"
                                       + (f" (limits scaled down to x{scale:.4f})" if scale != 1 else ""),
                                       attempts=attempt, limit_scale=scale)
        if failure is None:
            sd = np.maximum(sd, 0.0)
            try:
                chk = dense_check(arm, jp, grid, sd, check_per_interval, limits, tolerance)
            except FloatingPointError as exc:
                failure = TimingResult(TimingStatus.FAILED, str(exc), attempts=attempt, limit_scale=scale)
        if failure is not None:
            if result is None:
                return failure
            # a retry failed: keep the previous (overshooting) timing, marked unverified below
            result.reason = f"after the retry failed ({failure.reason}): "
            break
        o = chk.overshoot
        result = TimingResult(TimingStatus.OK, "", None, float(chk.tg[-1]), o["torque"], o["velocity"],
                              o["acceleration"], limit_scale=scale, attempts=attempt, refinements=refinements,
                              limit_factors={k: f.copy() for k, f in factors.items()}, gridpoints=grid, sd=sd)
        result.check = chk
        worst = chk.max_overshoot
        if not (worst > tolerance) or attempt == max_attempts:
            break
        bad = chk.bad_intervals
        refined = refine_grid(grid, bad)
        if refinements < max_refinements and len(refined) - 1 <= max_gridpoints:
            grid = refined
            refinements += 1
            log.debug("TOPP-RA overshoot %.3g%%, refining %d intervals", 100 * worst, int(bad.sum()))
        else:
            for k, jo in chk.joint_overshoot.items():
                if jo is not None:
                    broken = jo > tolerance
                    factors[k][broken] *= (1.0 - 0.25 * tolerance) / (1.0 + jo[broken])
            log.debug("TOPP-RA overshoot %.3g%%, backing off the broken limits", 100 * worst)
    assert result is not None and chk is not None
    if result.max_overshoot > tolerance:
        worst_name = max((k for k in LIMIT_NAMES if np.isfinite(result.check.overshoot[k])),
                         key=lambda k: result.check.overshoot[k])
        result.status = TimingStatus.UNVERIFIED
        result.reason += (f"the {worst_name} limit is still exceeded by {100 * result.max_overshoot:.3g}% "
                          f"between grid points after {result.attempts} TOPP-RA runs "
                          f"({result.refinements} grid refinements, limits scaled down to x"
                          f"{result.limit_scale:.4f}; tolerance {tolerance:g})")
    else:
        result.reason = ""
    chk = result.check
    sd, grid = result.sd, result.gridpoints
    tg = chk.tg

    # output samples
    if samples is None:
        result.trajectory = chk.trajectory()
        return result
    tt = np.linspace(0.0, tg[-1], max(int(samples), 2))
    i = np.clip(np.searchsorted(tg, tt, side="right") - 1, 0, len(tg) - 2)
    x = sd**2
    a = (x[1:] - x[:-1]) / (2 * np.diff(grid))
    lt = tt - tg[i]
    uu = np.minimum(grid[i] + sd[i] * lt + 0.5 * a[i] * lt**2, grid[i + 1])
    uu[-1] = grid[-1]
    qq, qqd, qqdd = _joint_kinematics(jp, uu, sd[i] + a[i] * lt, a[i])
    qqd[[0, -1]] = 0.0
    result.trajectory = Trajectory(times=tt, q=qq, qd=qqd, qdd=qqdd, tau=arm.inverse_dynamics(qq, qqd, qqdd))
    return result


#: largest grid density relative to the even spacing in arc length (see :func:`arc_length_grid`)
DENSITY_CAP = 8.0


def arc_length_grid(jp: JointPath, N: int, curvature_weight: bool = True,
                    max_points: int | None = None) -> np.ndarray | None:
    """Path parameters u of a grid of at least N intervals, evenly spaced in joint arc length, with
    extra points where the path bends sharply; ends exact; None if the grid is not increasing.

    With ``curvature_weight`` the grid equidistributes the density max(1, sqrt(kappa / kappa_med)) ds
    (kappa(s) = ||d2q/ds2|| the path's curvature, kappa_med its median): the error of a constant-
    acceleration timing between grid points grows as h^2 kappa, so intervals shrink as 1/sqrt(kappa)
    where the path bends more than usual (e.g. where a trajectory planner's path nearly stops and
    turns), and the number of intervals grows by the integral of that density (at most
    ``max_points`` intervals, when given).
    """
    N = int(N)
    if not curvature_weight:
        u_s = None
    else:
        m = max(4 * N, 2000)
        s = np.linspace(0.0, jp.length, m + 1)
        u = jp.parameter_at(s)
        d1, d2 = jp.derivative(u, 1), jp.derivative(u, 2)
        sp2 = np.maximum(np.sum(d1 * d1, axis=-1), 1e-300)
        t = d1 / np.sqrt(sp2)[:, None]
        normal = d2 - np.sum(d2 * t, axis=-1)[:, None] * t
        kappa = np.linalg.norm(normal, axis=-1) / sp2
        kappa = np.where(np.isfinite(kappa), kappa, 0.0)
        med = float(np.median(kappa))
        dens = np.clip(np.sqrt(kappa / med), 1.0, DENSITY_CAP) if med > 0 else np.ones_like(kappa)
        total = N * float(np.mean(0.5 * (dens[1:] + dens[:-1])))
        if max_points is not None and total > max_points > N:
            # shrink the extra density so the grid fits; the uniform part keeps steps <= L / N
            dens = 1.0 + (dens - 1.0) * (max_points - N) / (total - N)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(s))])
        Nw = max(N, int(np.ceil(N * cum[-1] / jp.length)))
        if max_points is not None:
            Nw = min(Nw, max(max_points, N))
        u_s = np.interp(np.linspace(0.0, cum[-1], Nw + 1), cum, s)
    s_grid = np.linspace(0.0, jp.length, N + 1) if u_s is None else u_s
    grid = jp.parameter_at(s_grid)
    grid[0], grid[-1] = jp.domain
    grid = np.maximum.accumulate(grid)
    return None if np.any(np.diff(grid) <= 0) else grid


def static_infeasibility(arm: PlanarArm, jp: JointPath, grid: np.ndarray, tlim: np.ndarray) -> str:
    """Why the path cannot be held still somewhere on the grid ('' if it can): the first joint over its
    torque limit at rest."""
    qs = jp(grid)
    st = arm.static_torques(qs)
    over = np.abs(st) - tlim
    if not np.any(over > 0):
        return ""
    i, j = np.unravel_index(np.argmax(over / tlim), over.shape)
    frac = 100 * jp.arc_length(grid[i]) / jp.length
    return (f"joint {j + 1} needs {abs(st[i, j]):.2f} N·m to hold the arm at {float(frac):.1f}% of the path, "
            f"over its limit {tlim[j]:.2f} N·m")

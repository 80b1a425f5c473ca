"""The dynamic ruler: the best timing of a geometric path at a fixed duration, under every limit.

For a path q(u) (a :class:`dynamics.paths.JointPath`), :func:`dynamic_ruler` finds the rest-to-rest
timing u(t) of duration T that minimises the torque cost

    J = integral_0^T sum_j (w_j tau_j(t))^2 dt

subject to |tau_j| <= tau_max_j, |qd_j| <= qd_max_j and |qdd_j| <= qdd_max_j (those given). This is
the path-timing problem of Verscheure, Demeulenaere, Swevers, De Schutter and Diehl ("Time-optimal path
tracking for robots: a convex optimization approach", IEEE TAC 54(10), 2009) with their energy
objective. With sigma = (u - u0) / (u1 - u0) in [0, 1], b(sigma) = sigma_dot^2 and a = sigma_ddot,

    qd = q' sqrt(b),   qdd = q' a + q'' b,   tau = m(sigma) a + c(sigma) b + g(sigma),

with m = M(q) q', c = M(q) q'' + q'^T Gamma(q) q' and g the gravity torque, all three from the arm's
batched RNEA (``arm.inverse_dynamics``): g = RNEA(q, 0, 0), m = RNEA(q, 0, q') - g,
c = RNEA(q, q', q'') - g (toppra's torque constraint uses the same three calls).

**Discretisation.** N intervals of the grid (:func:`_ruler_grid`): :func:`dynamics.timing.arc_length_grid`
(even in joint arc length, denser where the path bends) on N - 10 intervals, whose three intervals
at either end are cut into eight pieces growing geometrically (ratio 1.5) away from the end, and
whose point nearest each interior knot of the path's spline is moved onto the knot. The ends carry
most of the discretisation error otherwise: the energy-optimal timing often brakes hard into a
configuration that is expensive to hold, and the constant path acceleration of a coarse last
interval spends that holding torque for too long (thesis-lift: 1 % of the cost at N = 80); and a
kink of q'' at a knot inside an interval breaks the acceleration limit between the points where
it is imposed. b is linear and a constant on each interval (so
b_{i+1} - b_i = 2 a_i (sigma_{i+1} - sigma_i)), which is exactly toppra's constant-acceleration law
(:func:`dynamics.timing.dense_check` samples both the same way). Every limit is imposed at five
points of every interval (both one-sided ends included); speed and acceleration with a margin
(``_MARGIN``: 1e-3 and 5e-4 of the limit), the size of their overshoot between those points at the
default grid, so that the dense check passes on the first solve (the margin costs 0.04-0.08 % of
the cost on the shipped paths; when T is so close to T_min that the margin leaves no timing, the
NLP is solved without it). The interval's duration is the exact dt_i = 2 dsigma_i / (sqrt(b_i) + sqrt(b_{i+1})), and the
cost is Simpson's rule in time on the interval (the path speed is linear in time there, so the time
nodes' sigma is known in closed form; m, c, g there come from their quadratic interpolant through
the interval's ends and middle). The remaining error is first order in the interval length where
the acceleration limit binds (a constant on an interval cannot follow the limit): ``liftbench perf
ruler`` measures it against 4x the intervals.
Rest to rest: b = 0 at an end where q' != 0; where the path's own parameter stops
(q' = 0, e.g. a trajectory planner's path parameterised by its time), qd = 0 already and b is free.
Two more variables are the times the arm rests at the start and at the end (cost: the holding
torques' squares times the rest), because resting is often the cheapest way to spend the time T
(a hanging arm holds for free), and a grid in sigma alone can only approximate a stop to first order.

**Formulation, and why not a convex solver.** In (a, b) every constraint is linear and the cost is
convex (each term is a square over the concave sqrt(b_i) + sqrt(b_{i+1})), and so is the duration
sum(dt_i) <= T: the problem with "<= T" is convex (Verscheure's). But the scenario asks for the
duration T itself, and for a gravity-loaded arm the cheapest timing is often faster than T (holding
a load costs torque every second), so "= T" (with the rests) is needed and is not a convex
constraint. The ruler
therefore solves the equality-constrained problem with CasADi + Ipopt, in the variables
w_i = T sqrt(b_i) (the path speed scaled by T; smooth where sqrt(b) is not), from the feasible
initial guess of the time-optimal timing slowed down to T (tau then moves linearly from the
time-optimal torques, within the limits, towards the holding torques, also within them). When the
multiplier of the duration constraint has the sign of "<= T", the point is also a KKT point of
the convex relaxation, hence its global optimum: ``globally_optimal`` says so; otherwise the answer
is a local optimum (``globally_optimal = False``).

**Verification** (the project's 1e-4 rule). tau, qd and qdd are recomputed by the RNEA on
``check_per_interval`` points inside every interval. When a limit is exceeded by more than
``tolerance``, that limit is first tightened only in the intervals where it breaks, by the
overshoot measured there, and the NLP solved again on the same grid (its cached solver, from the
previous answer and multipliers: Ipopt's warm start, a few iterations; cold if that fails), at
most ``_LOCAL_BACKOFFS`` times per grid and only while each back-off at least halves the
overshoot (one it does not halve lies between the points, e.g. at a kink of the path); then the
intervals where it happens (and their neighbours) are cut in two and the NLP is solved again (at
most ``max_refinements`` times, each new grid with its own local back-offs); then the broken
limits are tightened everywhere by their measured overshoot; all within ``max_attempts`` solves.
A result that still overshoots has status ``unverified`` and says why. The cost reported is the
dense one (trapezoid over the check samples).

**T shorter than the path allows.** The time-optimal duration T_min comes from TOPP-RA
(:func:`dynamics.timing.toppra_trajectory`, verified the same way). When T < T_min no timing of
duration T keeps the limits; the path is then scored at T_min, where the time-optimal timing is the
only feasible one: its dense cost, ``feasible_at_T = False`` and ``duration_s = T_min``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynamics.arm import PlanarArm
from dynamics.paths import JointPath, as_joint_path
from dynamics.timing import (
    LIMIT_NAMES,
    DenseCheck,
    StatusFlags,
    TimingResult,
    TimingStatus,
    _limit,
    arc_length_grid,
    dense_check,
    refine_grid,
    static_infeasibility,
    toppra_trajectory,
)
from dynamics.trajectory import Trajectory

__all__ = ["DEFAULT_INTERVALS", "RulerResult", "dynamic_ruler", "path_coefficients"]

#: default number of grid intervals of the ruler's NLP (error against a 4x finer grid: ``liftbench perf ruler``)
DEFAULT_INTERVALS = 128
# TOPP-RA's verified timing bounds the minimum duration from above, and its grid can make it a few
# percent conservative: when T is short of it by at most this fraction, the NLP at T is tried anyway
NEAR_T_MIN = 0.1
#: w_i >= this in the interior (w = T sigma_dot: 1 is the mean path speed)
_W_MIN = 1e-6


@dataclass
class RulerResult(StatusFlags):
    """The dynamic ruler's answer for one path.

    Attributes:
        status: ``ok`` (found and verified), ``unverified`` (found, a limit exceeded by more than the
            tolerance on the dense check), ``infeasible`` (no timing keeps the limits at any duration,
            e.g. a configuration that cannot be held) or ``failed`` (numerical); see ``reason``.
        reason: why, when not ok; also says when the path was scored at T_min instead of T.
        cost: integral of sum_j (w_j tau_j)^2 dt along the ruler's timing, dense check, (N·m)^2·s.
        cost_unweighted: integral of tau^T tau dt along the same timing, (N·m)^2·s.
        duration_s: the duration the path was scored at (T, or T_min when T < T_min), s.
        requested_duration_s: T, s.
        feasible_at_T: T_min <= T (None when T_min is unknown).
        min_duration_s: T_min from TOPP-RA, s (nan when infeasible / failed).
        min_duration_verified: TOPP-RA's result kept every limit densely (status ok).
        verified: the scored timing keeps every limit densely within the tolerance.
        overshoot: limit name -> max |x_j| / x_max_j - 1 over the dense samples of the scored timing.
        dwell_s: time the energy-optimal timing rests at the start and at the end, s (when holding
            still there is the cheapest way to spend time: e.g. a hanging arm holds for free).
        scored_on: ``"energy-optimal at T"`` or ``"time-optimal (T < T_min)"`` ("" when none).
        globally_optimal: the NLP's answer is the global optimum (see the module docstring); None
            when no NLP was solved.
        nlp_cost: the NLP's own (discretised) cost, (N·m)^2·s.
        ipopt_status, iterations, solves, refinements, solve_time_s: about the NLP solves.
        trajectory: the scored timing's samples (interval right ends dropped, see DenseCheck).
        gridpoints, sd: the grid in u and du/dt at its points (constant d2u/dt2 in between).
        toppra: TOPP-RA's :class:`TimingResult`.
    """

    status: TimingStatus
    reason: str = ""
    cost: float = float("nan")
    cost_unweighted: float = float("nan")
    duration_s: float = float("nan")
    requested_duration_s: float = float("nan")
    feasible_at_T: bool | None = None
    min_duration_s: float = float("nan")
    min_duration_verified: bool = False
    verified: bool = False
    overshoot: dict[str, float] = field(default_factory=dict)
    scored_on: str = ""
    globally_optimal: bool | None = None
    dwell_s: tuple[float, float] = (0.0, 0.0)
    nlp_cost: float = float("nan")
    ipopt_status: str = ""
    iterations: int = 0
    solves: int = 0
    refinements: int = 0
    solve_time_s: float = 0.0
    trajectory: Trajectory | None = field(default=None, repr=False)
    gridpoints: np.ndarray | None = field(default=None, repr=False)
    sd: np.ndarray | None = field(default=None, repr=False)
    check: DenseCheck | None = field(default=None, repr=False)
    toppra: TimingResult | None = field(default=None, repr=False)



def path_coefficients(arm: PlanarArm, jp: JointPath, grid: np.ndarray) -> dict[str, np.ndarray]:
    """tau = m a + c b + g along the path in sigma = (u - u0) / (u1 - u0), at grid points u (N+1,).

    Returns a dict of (N+1, n) arrays: ``m``, ``c``, ``g`` (N·m per unit of a, b, 1) and ``d1``, ``d2``
    (q' and q'' in sigma, rad).
    """
    span = jp.domain[1] - jp.domain[0]
    q = jp(grid)
    d1 = jp.derivative(grid, 1) * span
    d2 = jp.derivative(grid, 2) * span**2
    zero = np.zeros_like(q)
    g = arm.inverse_dynamics(q, zero, zero)
    m = arm.inverse_dynamics(q, zero, d1) - g
    c = arm.inverse_dynamics(q, d1, d2) - g
    return {"m": m, "c": c, "g": g, "d1": d1, "d2": d2}


#: the grid's end grading (see :func:`_ruler_grid`)
_END_COARSE, _END_PIECES, _END_RATIO = 3, 8, 1.5
#: NLP re-solves on the same grid with the broken limits tightened where they break, before refining
_LOCAL_BACKOFFS = 2
_MARGIN = {"velocity": 1e-3, "acceleration": 5e-4, "torque": 0.0}
_SOLVERS: dict[tuple, Any] = {}
_INTERVAL: dict[tuple, Any] = {}
#: points of every interval where the limits are imposed, at fractions r / (_K - 1) in sigma
_K = 5
#: Simpson weights on an interval's ends and middle in time (sum 1)
_SIMPSON = np.array([1.0, 4.0, 1.0]) / 6.0


def _plen(n: int) -> int:
    """Entries of one interval's parameter vector p_i for n joints."""
    return 1 + 5 * n * _K + 3 * n + 1 + (_K - 2)


def _interval_function(n: int, has_tau: bool, has_acc: bool, has_vel: bool) -> Any:
    """CasADi function of one grid interval: (w_i, w_{i+1}, p_i) -> (constraints, cost, dt / T).

    p_i = [dsig; (m, c, g, d1, d2) at the _K points of the interval (5 n _K); 1/tau_max, 1/qdd_max,
    weights (3 n); 1/T^2; max_j (q'_j / qd_max_j)^2 at the _K - 2 interior points]. b is linear and
    a constant on the interval, so tau, qdd and qd^2 are exact at every point. The constraints are
    those of the limits present: tau / tau_max and qdd / qdd_max in [-1, 1] at every point (n _K
    each), the squared speed over its limit <= 1 at the interior points (at the grid points it is a
    bound on w).
    """
    key = (n, has_tau, has_acc, has_vel)
    if key in _INTERVAL:
        return _INTERVAL[key]
    import casadi as ca

    w0, w1 = ca.SX.sym("w0"), ca.SX.sym("w1")
    p = ca.SX.sym("p", _plen(n))
    dsig = p[0]
    pts = [[p[1 + (5 * j + r) * n: 1 + (5 * j + r + 1) * n] for r in range(5)] for j in range(_K)]
    base = 1 + 5 * n * _K
    itau, ia, wt = (p[base + r * n: base + (r + 1) * n] for r in range(3))
    iT2 = p[base + 3 * n]
    smid = p[base + 3 * n + 1: base + 3 * n + 1 + _K - 2]
    b0, b1 = w0**2, w1**2
    a = (b1 - b0) / (2 * dsig)
    dt = 2 * dsig / (w0 + w1)
    cons = []
    for j, (m, c, g, d1, d2) in enumerate(pts):
        bb = b0 + (b1 - b0) * (j / (_K - 1))
        tau = (m * a + c * bb) * iT2 + g
        if has_tau:
            cons.append(tau * itau)
        if has_acc:
            cons.append((d1 * a + d2 * bb) * iT2 * ia)
        if has_vel and 0 < j < _K - 1:
            cons.append(bb * iT2 * smid[j - 1])
    # the cost by Simpson's rule in time: with a constant, the path speed is linear in time, so the
    # point at time fraction theta is at sigma fraction f = theta (2 w0 + theta (w1 - w0)) / (w0 + w1);
    # m, c, g there from their quadratic interpolant through the interval's ends and middle (a
    # quartic through all _K points costs ~30 % more solve time for a 1e-5 change of the dense cost)
    use = (0, (_K - 1) // 2, _K - 1)  # the interval's ends and middle
    nodes = np.array([0.0, 0.5, 1.0])
    rate = 0
    for th, weight in zip(nodes, _SIMPSON, strict=True):
        fr = th * (2 * w0 + th * (w1 - w0)) / (w0 + w1)
        basis = [np.prod([(fr - nodes[r]) / (nodes[j] - nodes[r]) for r in range(3) if r != j]) for j in range(3)]
        mi, ci, gi = (sum(basis[j] * pts[use[j]][r] for j in range(3)) for r in range(3))
        tau = (mi * a + ci * (b0 + (b1 - b0) * fr)) * iT2 + gi
        rate = rate + weight * ca.sumsqr(tau * wt)
    f = ca.Function("interval", [w0, w1, p], [ca.vertcat(*cons) if cons else ca.SX(0, 1), dt * rate, dt])
    _INTERVAL[key] = f
    return f


def _solver(N: int, n: int, rest0: bool, rest1: bool, has: tuple[bool, bool, bool], warm: bool = False) -> Any:
    """The CasADi/Ipopt solver of the ruler's NLP for N intervals and n joints (built once, cached).

    Parameters: the intervals' p_i (see :func:`_interval_function`) as a column-major
    len(p_i) x N matrix, then T, the cost scale and the holding costs at the ends. ``warm``: the
    variant for a re-solve from a previous answer and its multipliers (Ipopt's warm start, a small
    initial barrier parameter: a few iterations where a cold start takes ~20).
    """
    key = (N, n, rest0, rest1, has, warm)
    if key in _SOLVERS:
        return _SOLVERS[key]
    import casadi as ca

    has_tau, has_acc, has_vel = has
    F = _interval_function(n, has_tau, has_acc, has_vel).map(N, "serial")
    k = _plen(n)
    x = ca.MX.sym("x", N + 3)  # w (N + 1), then the dwell times at the start and the end over T
    w, dwell = x[: N + 1], x[N + 1:]
    P = ca.MX.sym("p", k * N + 4)
    Pm = ca.reshape(P[: k * N], k, N)
    T, jscale, hold0, hold1 = P[k * N], P[k * N + 1], P[k * N + 2], P[k * N + 3]
    G, R, D = F(w[:-1].T, w[1:].T, Pm)
    g = ca.vertcat(ca.vec(G), ca.sum2(D) + dwell[0] + dwell[1])
    nlp = {"x": x, "p": P, "f": (ca.sum2(R) + dwell[0] * hold0 + dwell[1] * hold1) * T / jscale, "g": g}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-9,
            "ipopt.acceptable_tol": 1e-6, "ipopt.max_iter": 500, "ipopt.mu_strategy": "adaptive",
            "ipopt.constr_viol_tol": 1e-10, "ipopt.bound_relax_factor": 0.0, "expand": True,
            # the constraints are already scaled to [-1, 1]: MUMPS' own scaling only costs time (~35 %)
            "ipopt.mumps_scaling": 0, "ipopt.mumps_permuting_scaling": 0}
    if warm:
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                     "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-6})
    solver = ca.nlpsol("ruler", "ipopt", nlp, opts)
    lbx = np.full(N + 3, _W_MIN)
    lbx[0] = lbx[N] = 0.0
    lbx[N + 1:] = 0.0
    entry = (solver, lbx)  # the constraints' bounds depend on the limits' factors: see _solve
    _SOLVERS[key] = entry
    return entry


def _ruler_grid(jp: JointPath, N: int) -> np.ndarray | None:
    """The NLP's grid of N intervals: :func:`arc_length_grid`, with its ``_END_COARSE`` intervals at
    either end cut into ``_END_PIECES`` pieces growing geometrically (ratio ``_END_RATIO``) away
    from the end (None if not increasing)."""
    k, m = _END_COARSE, _END_PIECES
    N0 = N - 2 * (m - k)
    if N0 < 2 * k + 2:
        return arc_length_grid(jp, N, max_points=N)
    g = arc_length_grid(jp, N0, max_points=N0)
    if g is None:
        return None
    fr = np.concatenate([[0.0], np.cumsum(_END_RATIO ** np.arange(m))])
    fr /= fr[-1]
    left = g[0] + (g[k] - g[0]) * fr
    right = (g[-1] - (g[-1] - g[-1 - k]) * fr)[::-1]
    grid = np.concatenate([left, g[k + 1: -1 - k], right])
    return _snap_to_knots(jp, grid)


def _snap_to_knots(jp: JointPath, grid: np.ndarray) -> np.ndarray | None:
    """The grid with its point nearest to each interior knot of the path's curve moved onto it, when
    the knots are at most half as many as the points (else, or when the moved grid would not
    increase, the grid as it is; None if that does not increase): q'' of a cubic spline has a kink
    at a knot, and a kink between the points where the limits are imposed breaks the acceleration
    limit there."""
    kn = getattr(jp.curve, "knots", None)
    if kn is None:
        return None if np.any(np.diff(grid) <= 0) else grid
    kn = np.unique(np.asarray(kn, dtype=float).reshape(-1))
    kn = kn[(kn > grid[0]) & (kn < grid[-1])]
    g = grid.copy()
    if 0 < len(kn) <= len(g) // 2:
        i = np.clip(np.searchsorted(g, kn), 1, len(g) - 1)
        i = np.where(np.abs(g[i - 1] - kn) < np.abs(g[i] - kn), i - 1, i)
        i = np.clip(i, 1, len(g) - 2)  # the ends stay
        g[i] = kn
    if np.all(np.diff(g) > 0):
        return g
    return None if np.any(np.diff(grid) <= 0) else grid


def _inv(lim: np.ndarray | None, n: int) -> np.ndarray:
    return np.zeros(n) if lim is None else 1.0 / lim


def dynamic_ruler(
    arm: PlanarArm,
    path: Any,
    duration_s: float,
    qd_max: Any = None,
    qdd_max: Any = None,
    tau_max: Any = None,
    *,
    torque_weight: Any = None,
    intervals: int = DEFAULT_INTERVALS,
    check_per_interval: int = 8,
    tolerance: float = 1e-4,
    max_attempts: int = 5,
    max_refinements: int = 3,
    timing: TimingResult | None = None,
    time_optimal: bool = True,
) -> RulerResult:
    """The minimum of integral sum_j (w_j tau_j)^2 dt over rest-to-rest timings of a path (see the module).

    Args:
        arm: the arm (tau from its RNEA).
        path: a :class:`JointPath`, a curve with ``__call__``/``derivative``, or (k, n) waypoints.
        duration_s: T, s (> 0).
        qd_max, qdd_max, tau_max: limits per joint (rad/s, rad/s^2, N·m), None for none.
        torque_weight: w (n,) (default ones).
        intervals: N, grid intervals of the NLP (before the curvature-weighted extra points).
        check_per_interval: dense check samples per interval.
        tolerance: accepted relative overshoot of any limit on the dense check.
        max_attempts: largest number of NLP solves (refinements and back-offs included).
        max_refinements: largest number of grid refinements.
        timing: TOPP-RA's result for the same path and limits, when already computed.
        time_optimal: run TOPP-RA for T_min (when ``timing`` is None). False: solve at T from a
            constant-speed guess, without T_min (``feasible_at_T`` then only says whether that
            solve kept the limits).

    Returns:
        a :class:`RulerResult`; infeasible paths and solver failures are statuses, not exceptions.
    """
    jp = as_joint_path(path)
    n = arm.n
    if jp.dof != n:
        raise ValueError(f"path has {jp.dof} joints but the arm has {n}")
    T = float(duration_s)
    if not (T > 0 and np.isfinite(T)):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s!r}")
    vlim, alim, tlim = _limit(qd_max, n, "qd_max"), _limit(qdd_max, n, "qdd_max"), _limit(tau_max, n, "tau_max")
    wt = np.ones(n) if torque_weight is None else np.broadcast_to(np.asarray(torque_weight, float), (n,)).copy()
    limits = {"velocity": vlim, "acceleration": alim, "torque": tlim}
    out = RulerResult(TimingStatus.FAILED, requested_duration_s=T)
    if jp.length == 0:
        return _hold_still(arm, jp, T, wt, tlim, out)
    if tlim is not None:
        reason = static_infeasibility(arm, jp, arc_length_grid(jp, 400, curvature_weight=False), tlim)
        if reason:
            out.status, out.reason = TimingStatus.INFEASIBLE, reason
            return out

    # ---- the time-optimal duration (TOPP-RA), and whether T is feasible
    if timing is None and time_optimal and any(v is not None for v in limits.values()):
        timing = toppra_trajectory(arm, jp, vlim, alim, tlim, samples=2)
    out.toppra = timing
    if timing is not None:
        if timing.found:
            out.min_duration_s = timing.duration_s
            out.min_duration_verified = timing.ok
            out.feasible_at_T = bool(timing.duration_s <= T)
        elif timing.status is TimingStatus.INFEASIBLE:
            out.status, out.reason = TimingStatus.INFEASIBLE, f"no timing keeps the limits: {timing.reason}"
            return out
        else:
            out.reason = f"TOPP-RA {timing.status.value}: {timing.reason}; "
    if timing is not None and timing.found and timing.duration_s >= T * (1.0 + NEAR_T_MIN):
        return _score_time_optimal(out, timing, wt, tolerance,
                                   f"T = {T:g} s is shorter than the path's time-optimal duration "
                                   f"{timing.duration_s:.4g} s: scored at that duration")

    # ---- the energy-optimal timing at T
    grid = _ruler_grid(jp, intervals)
    if grid is None:
        out.reason += "could not place an increasing grid on the path"
        return out
    span = jp.domain[1] - jp.domain[0]
    tol_rest = 1e-9 * jp.length / span
    rest0 = bool(np.linalg.norm(jp.derivative(jp.domain[0], 1)) > tol_rest)
    rest1 = bool(np.linalg.norm(jp.derivative(jp.domain[1], 1)) > tol_rest)
    w0 = _initial_guess(jp, grid, T, timing)
    # per interval and joint, the fraction of each limit the NLP imposes at the interval's points
    factors = {k: np.full((len(grid) - 1, n), 1.0 - _MARGIN[k]) for k, v in limits.items() if v is not None}
    margined = any(_MARGIN[k] > 0 for k in factors)
    local, over_prev = 0, np.inf
    chk = None
    t_start = time.perf_counter()
    best: dict[str, Any] | None = None
    for attempt in range(1, max_attempts + 1):
        sol = _solve(arm, jp, grid, w0, T, wt, limits, factors, rest0, rest1,
                     warm=None if best is None else best["sol"])
        out.solves, out.iterations = attempt, out.iterations + sol["iterations"]
        out.ipopt_status = sol["status"]
        if not sol["success"]:
            if best is None and margined and attempt < max_attempts:
                # T within the margin of the time-optimal duration: solve without it (the dense check decides)
                factors = {k: np.ones_like(f) for k, f in factors.items()}
                margined = False
                continue
            if best is None:
                out.solve_time_s = time.perf_counter() - t_start
                if timing is None and any(v is not None for v in limits.values()):
                    # no T_min yet (time_optimal=False): T may be too short; find out now
                    timing = toppra_trajectory(arm, jp, vlim, alim, tlim, samples=2)
                    out.toppra = timing
                    if timing.found:
                        out.min_duration_s, out.min_duration_verified = timing.duration_s, timing.ok
                        out.feasible_at_T = bool(timing.duration_s <= T)
                if timing is not None and timing.found:
                    why = (f"T = {T:g} s is shorter than the path's time-optimal duration {timing.duration_s:.4g} s"
                           if timing.duration_s >= T else f"Ipopt failed at T ({sol['status']})")
                    return _score_time_optimal(out, timing, wt, tolerance, why + ": scored at the time-optimal "
                                               "duration instead")
                out.reason += f"Ipopt failed: {sol['status']}"
                return out
            break  # keep the previous (overshooting) answer
        sd = sol["w"] / T * span
        try:
            chk = dense_check(arm, jp, grid, sd, check_per_interval, limits, tolerance)
        except FloatingPointError as exc:
            out.reason += str(exc)
            return out
        best = {"grid": grid, "sd": sd, "chk": chk, "sol": sol}
        if not (chk.max_overshoot > tolerance) or attempt == max_attempts:
            break
        # a local back-off helps where a limit binds at the points; an overshoot it did not halve
        # lies between them (a kink of the path, a coarse interval): refine
        if local < _LOCAL_BACKOFFS and (local == 0 or chk.max_overshoot < 0.5 * over_prev):
            # tighten each broken limit only in the intervals where it is broken, by the overshoot
            # measured there (same grid: the cached solver, from the previous answer)
            per = check_per_interval + 1
            for k, v in limits.items():
                if v is not None:
                    x = {"velocity": chk.qd, "acceleration": chk.qdd, "torque": chk.tau}[k]
                    o = (np.abs(x) / v - 1.0).reshape(len(grid) - 1, per, n).max(axis=1)
                    broken = o > tolerance
                    factors[k][broken] *= (1.0 - 0.25 * tolerance) / (1.0 + o[broken])
            local += 1
            over_prev = chk.max_overshoot
            w0 = sol["x"]
        elif out.refinements < max_refinements:
            grid_new = _snap_to_knots(jp, refine_grid(grid, chk.bad_intervals))
            w0 = np.concatenate([np.sqrt(np.interp(grid_new, grid, sd**2)) * T / span, sol["dwell_s"] / T])
            # each new interval keeps the factors of the interval it was cut from
            parent = np.searchsorted(grid, 0.5 * (grid_new[:-1] + grid_new[1:])) - 1
            factors = {k: f[parent] for k, f in factors.items()}
            grid = grid_new
            out.refinements += 1
            local = 0  # the new grid gets its own local back-offs
        else:
            for k, jo in chk.joint_overshoot.items():
                if jo is not None:
                    broken = jo > tolerance
                    factors[k][:, broken] *= (1.0 - 0.25 * tolerance) / (1.0 + jo[broken])
            w0 = sol["x"]
    out.solve_time_s = time.perf_counter() - t_start
    assert best is not None
    chk, sol = best["chk"], best["sol"]
    out.gridpoints, out.sd, out.check = best["grid"], best["sd"], chk
    out.nlp_cost = sol["f"]
    out.globally_optimal = sol["lam_duration"] >= -1e-9 * max(1.0, abs(sol["f_scaled"]))
    out.scored_on = "energy-optimal at T"
    d0, d1 = (float(x) for x in sol["dwell_s"])
    out.dwell_s = (d0, d1)
    out.duration_s = float(chk.tg[-1]) + d0 + d1
    tr = chk.trajectory()
    hold = arm.inverse_dynamics(tr.q[[0, -1]], 0 * tr.q[[0, -1]], 0 * tr.q[[0, -1]])
    out.cost = chk.cost(wt) + d0 * float(np.sum((wt * hold[0]) ** 2)) + d1 * float(np.sum((wt * hold[1]) ** 2))
    out.cost_unweighted = chk.cost() + d0 * float(np.sum(hold[0] ** 2)) + d1 * float(np.sum(hold[1] ** 2))
    out.overshoot = dict(chk.overshoot)
    out.trajectory = _dwell_trajectory(tr, hold, d0, d1)
    out.verified = not (chk.max_overshoot > tolerance)
    if out.verified:
        # a verified timing of duration T: feasible at T, whatever TOPP-RA's (conservative) figure said
        out.feasible_at_T = True
        if out.min_duration_s > out.duration_s:  # (nan stays nan: TOPP-RA gave no figure)
            out.min_duration_s = out.duration_s
    if out.verified:
        out.status = TimingStatus.OK
    else:
        worst = max((k for k in LIMIT_NAMES if np.isfinite(chk.overshoot[k])), key=lambda k: chk.overshoot[k])
        out.status = TimingStatus.UNVERIFIED
        out.reason += (f"the {worst} limit is exceeded by {100 * chk.max_overshoot:.3g}% between grid points "
                       f"after {out.solves} solves ({out.refinements} refinements); tolerance {tolerance:g}")
    return out


def _solve(arm: PlanarArm, jp: JointPath, grid: np.ndarray, w0: np.ndarray, T: float, wt: np.ndarray,
           limits: dict[str, np.ndarray | None], factors: dict[str, np.ndarray], rest0: bool,
           rest1: bool, warm: dict[str, Any] | None = None) -> dict[str, Any]:
    """One Ipopt solve of the ruler's NLP on a grid, from w0; on interval i the NLP imposes
    ``factors[k][i] * limits[k]`` (factors (N, n) per limit present)."""
    n = arm.n
    N = len(grid) - 1
    co = path_coefficients(arm, jp, grid)
    fr = np.arange(1, _K - 1) / (_K - 1)
    inner = [path_coefficients(arm, jp, grid[:-1] + f * np.diff(grid)) for f in fr]
    span = jp.domain[1] - jp.domain[0]
    dsig = np.diff(grid) / span
    jscale = max(float(T * np.mean(np.sum((wt * co["g"]) ** 2, axis=1))), 1e-12)
    names = ("m", "c", "g", "d1", "d2")
    blocks = ([np.hstack([co[k][:-1] for k in names])] + [np.hstack([c[k] for k in names]) for c in inner]
              + [np.hstack([co[k][1:] for k in names])])
    vlim = limits["velocity"]
    ones = np.ones((N, n))
    fv = factors.get("velocity", ones)
    iv = np.zeros((N, n)) if vlim is None else 1.0 / (vlim * fv)  # (N, n)
    smid = np.stack([np.max((c["d1"] * iv) ** 2, axis=1) for c in inner], axis=1)  # (N, _K - 2)
    lims = np.concatenate([_inv(limits["torque"], n), _inv(limits["acceleration"], n), wt, [1.0 / T**2]])
    Pm = np.hstack([dsig[:, None], *blocks, np.repeat(lims[None, :], N, axis=0), smid])  # (N, k)
    hold = np.sum((wt * co["g"][[0, -1]]) ** 2, axis=1)  # holding still at either end, per second
    p = np.concatenate([Pm.reshape(-1), [T, jscale], hold])  # column-major k x N = row-major N x k
    has = tuple(limits[k] is not None for k in ("torque", "acceleration", "velocity"))
    warm = warm if (warm is not None and len(warm["lam_x"]) == N + 3) else None
    solver, lbx = _solver(N, n, rest0, rest1, has, warm is not None)
    # the bounds of one interval's constraints, in the order of _interval_function
    ub_parts = []
    for j in range(_K):
        for k in ("torque", "acceleration"):
            if limits[k] is not None:
                ub_parts.append(factors[k])
        if vlim is not None and 0 < j < _K - 1:
            ub_parts.append(np.full((N, 1), np.inf))  # marks the one-sided speed rows
    if ub_parts:
        ub = np.hstack(ub_parts)
        lb = np.where(np.isinf(ub), -np.inf, -ub)
        ub = np.where(np.isinf(ub), 1.0, ub)
        lbg, ubg = np.concatenate([lb.reshape(-1), [1.0]]), np.concatenate([ub.reshape(-1), [1.0]])
    else:
        lbg = ubg = np.ones(1)
    # the speed limit at the grid points bounds w = T sigma_dot: |q'_j| w / T <= qd_max_j
    if vlim is not None:
        ivp = np.vstack([iv[:1], np.maximum(iv[:-1], iv[1:]), iv[-1:]])  # the tighter neighbour
        with np.errstate(divide="ignore"):
            ubx = T / np.max(np.abs(co["d1"]) * ivp, axis=1)
    else:
        ubx = np.full(N + 1, np.inf)
    ubx = np.where(np.isfinite(ubx), ubx, np.inf)
    if rest0:
        ubx[0] = 0.0
    if rest1:
        ubx[-1] = 0.0
    ubx = np.concatenate([ubx, [np.inf, np.inf]])
    lo = lbx.copy()
    lo[1:N] = np.minimum(lo[1:N], 0.5 * ubx[1:N])
    w0 = np.asarray(w0, dtype=float)
    d0 = np.zeros(2) if len(w0) == N + 1 else w0[N + 1:]
    x0 = np.clip(np.concatenate([w0[: N + 1], d0]), lo, ubx)
    x0[1:N] = np.clip(np.maximum(x0[1:N], 10 * _W_MIN), None, ubx[1:N])
    kw = {} if warm is None else {"lam_x0": warm["lam_x"], "lam_g0": warm["lam_g"]}
    res = solver(x0=x0, p=p, lbg=lbg, ubg=ubg, lbx=lo, ubx=ubx, **kw)
    st = solver.stats()
    status = str(st.get("return_status", ""))
    success = bool(st.get("success", False)) or status == "Solved_To_Acceptable_Level"
    xs = np.asarray(res["x"], dtype=float).reshape(-1)
    if warm is not None and not (success and np.all(np.isfinite(xs))):
        # the warm start's small barrier parameter can stall: the cold solver from the same point
        cold = _solve(arm, jp, grid, w0, T, wt, limits, factors, rest0, rest1)
        cold["iterations"] += int(st.get("iter_count", 0))
        return cold
    w, dwell = xs[: N + 1], np.maximum(xs[N + 1:], 0.0) * T
    lam = float(np.asarray(res["lam_g"]).reshape(-1)[-1])
    f_scaled = float(res["f"])
    return {"w": np.maximum(w, 0.0), "dwell_s": dwell, "x": xs, "success": success and bool(np.all(np.isfinite(w))),
            "status": status,
            "iterations": int(st.get("iter_count", 0)), "f": f_scaled * jscale, "f_scaled": f_scaled,
            "lam_duration": lam, "lam_x": np.asarray(res["lam_x"], dtype=float).reshape(-1),
            "lam_g": np.asarray(res["lam_g"], dtype=float).reshape(-1)}


def _dwell_trajectory(tr: Trajectory, hold: np.ndarray, d0: float, d1: float, eps: float = 1e-9) -> Trajectory:
    """The motion's samples with the rest at its start (d0 s) and its end (d1 s) added as samples
    (holding torques ``hold`` (2, n), N·m)."""
    z = np.zeros((1, tr.q.shape[1]))
    parts = []
    if d0 > eps:
        parts.append((np.array([0.0]), tr.q[:1], z, z, hold[:1]))
    t = tr.times + (d0 if d0 > eps else 0.0)
    parts.append((t, tr.q, tr.qd, tr.qdd, tr.tau))
    if d1 > eps:
        parts.append((np.array([t[-1] + d1]), tr.q[-1:], z, z, hold[1:]))
    cat = [np.concatenate([p[i] for p in parts]) for i in range(5)]
    return Trajectory(times=cat[0], q=cat[1], qd=cat[2], qdd=cat[3], tau=cat[4])


def _initial_guess(jp: JointPath, grid: np.ndarray, T: float, timing: TimingResult | None) -> np.ndarray:
    """w = T sigma_dot on the grid: the time-optimal timing slowed to T (feasible, see the module), else a
    constant speed in arc length (ramped at the ends)."""
    span = jp.domain[1] - jp.domain[0]
    if timing is not None and timing.found and timing.sd is not None and timing.duration_s > 0:
        x = np.interp(grid, timing.gridpoints, timing.sd**2)
        return np.sqrt(x) / span * timing.duration_s
    s = jp.arc_length(grid) / jp.length
    speed = jp.speed(grid) * span / jp.length  # ds/dsigma per unit total length
    v = 1.5 * np.minimum(1.0, 4 * np.minimum(s, 1 - s)) ** 0.5
    return v / np.maximum(speed, 1e-9)


def _score_time_optimal(out: RulerResult, timing: TimingResult, wt: np.ndarray, tolerance: float,
                        why: str) -> RulerResult:
    chk = timing.check
    out.scored_on = "time-optimal (T < T_min)"
    out.duration_s = float(chk.tg[-1])
    out.cost, out.cost_unweighted = chk.cost(wt), chk.cost()
    out.overshoot = dict(chk.overshoot)
    out.trajectory = chk.trajectory()
    out.gridpoints, out.sd, out.check = timing.gridpoints, timing.sd, chk
    out.verified = timing.ok
    out.status = timing.status
    out.reason += why + ("" if timing.ok else f"; {timing.reason}")
    return out


def _hold_still(arm: PlanarArm, jp: JointPath, T: float, wt: np.ndarray, tlim: np.ndarray | None,
                out: RulerResult) -> RulerResult:
    """A zero-length path: the arm holds its configuration for T."""
    q = jp(np.array([jp.domain[0], jp.domain[0]]))
    z = np.zeros_like(q)
    tau = arm.inverse_dynamics(q, z, z)
    out.trajectory = Trajectory(times=np.array([0.0, T]), q=q, qd=z, qdd=z.copy(), tau=tau)
    out.cost = float(T * np.sum((wt * tau[0]) ** 2))
    out.cost_unweighted = float(T * np.sum(tau[0] ** 2))
    out.duration_s, out.min_duration_s, out.min_duration_verified = T, 0.0, True
    held = tlim is None or bool(np.all(np.abs(tau[0]) <= tlim * (1 + 1e-12)))
    out.feasible_at_T = out.verified = held
    out.status = TimingStatus.OK if held else TimingStatus.INFEASIBLE
    out.reason = "zero-length path: the arm holds still" + ("" if held else " beyond its torque limit")
    out.scored_on = "holding still"
    return out

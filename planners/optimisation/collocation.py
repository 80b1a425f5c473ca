"""Direct collocation with CasADi + Ipopt: a locally optimal path (static mode) or trajectory (dynamic mode).

Two problems, one planner (``collocation``):

``mode = "dynamic"``: minimise J = integral_0^T ||W tau(t)||^2 dt, (N·m)^2·s, over a fixed
duration T = ``problem.duration_s``, rest to rest (qd = 0 at both ends; qdd free), with W =
diag(``problem.torque_weight``) as in the static objective (so J at rest is the static rate
times T; the evaluator's ``dynamic_cost_N2m2s`` is unweighted, the same when W = 1). Constraints
at every collocation point: joint bounds, dynamic torque limits |tau_j| <= tau_max_j, static
torque limits (part of the problem's definition of a valid configuration), speed limits
``problem.qd_max`` when set (``qdd_max`` on request), no link touching an obstacle; joint and
speed bounds also at 7 points inside every interval (linear constraints).

``mode = "static"``: the continuous counterpart of the lattice search. N+1 points from start to
goal, equally spaced in joint space (||q_k+1 - q_k||^2 = ||q_k - q_k-1||^2), minimising the
trapezoid sum sum_k ||q_k+1 - q_k|| (c_k + c_k+1) / 2 of the static rate c(q) =
||W tau_g(q)||^2 + length_weight (``problem.static_cost_rate``, built on
:func:`dynamics.symbolic.static_torques_expr`), under the same validity constraints (static
torques, bounds, obstacles) at the points and at ``segment_checks`` points inside every segment.
Equal spacing stops the optimiser exploiting the quadrature (bunching points where c is low and
jumping over costly regions); ``plan.cost`` is ``problem.path_static_cost`` of the answer.

Formulation (dynamic). States (q, qd) with the joint accelerations qdd as the control, and tau =
RNEA(q, qd, qdd) an explicit expression built by :func:`dynamics.symbolic.inverse_dynamics_expr`
from the one RNEA of :mod:`dynamics.arm`. The alternative, tau as the control with forward
dynamics qdd = M(q)^-1 (tau - h), needs a symbolic n x n inverse (or an implicit M qdd = tau - h
constraint, i.e. qdd as variables anyway) whose expressions grow quickly with n, while the RNEA
is O(n) and its derivatives stay sparse; the objective and the torque limits are then direct
functions of the variables. Torques being expressions, the "control guess" is implied: a guess
at rest has the gravity torques.

Schemes. ``hermite_simpson`` (default; separated form, midpoint variables, Simpson quadrature;
Kelly 2017, sec. 4) or ``trapezoidal`` (Kelly 2017, sec. 3). Hermite-Simpson is the default
because it is 4th order against 2nd and it shows: on two-link the largest difference between the
collocated torques and the inverse dynamics of the output trajectory is 0.19 / 0.11 / 0.05 /
0.014 N·m at N = 20 / 40 / 80 / 160 against 4.8 / 4.4 / 6.0 / 4.9 N·m for trapezoidal (whose
knot accelerations converge slowly), which fails the 2 % verification at every N; it costs about
twice the variables. Reference: M. Kelly, "An introduction to trajectory optimization: how to do
your own direct collocation", SIAM Review 59(4), 2017.

Output. ``plan.waypoints``: the N+1 knot configurations. Dynamic mode: ``plan.trajectory``, the
quintic Hermite interpolant of the knots' (q, qd, qdd) sampled ``verify_samples`` times per
interval, so qd = dq/dt and qdd = dqd/dt exactly (C2) and tau = ``arm.inverse_dynamics`` of
them; ``plan.cost`` its integral of ||W tau||^2 dt (trapezoid rule on the samples), the NLP's own
quadrature in ``stats["objective"]``.

Obstacles. Every link segment a-b at every check point is kept apart from every circle and box
by a separating line n . x = c with its own variables (n, c): ||n||^2 <= 1, n . a - c >=
r_link + margin, n . b - c >= r_link + margin, and the obstacle on the other side (n . center +
r <= c for a circle, n . v <= c for the four corners of a box). For convex shapes a separating
line with margin exists exactly when the distance is at least that margin, so the constraint is
exact, smooth (bilinear) and needs no min/clip. The floor is linear in the joint positions: every
joint and the tip stays above floor + r_link + margin. A local method started from a straight
line through an obstacle can converge to local infeasibility (measured: dynamic mode, a disc
across the path of two-link): start it from a global planner's path (``warm_start``).

Verification: the answer is checked, not trusted. On the dense samples, tau recomputed by
``arm.inverse_dynamics`` is compared with the solution's torques interpolated as the scheme
assumes (``tau_residual_Nm``); ``problem.path_valid`` must hold on the samples (on the polyline in
static mode), torque and speed limits to ``verify_tolerance``. When a limit is broken between the
check points (a link cutting an obstacle's corner, a torque peak), the NLP is re-solved from the
answer with finer checks or wider margins (``max_refinements``); still failing, an Ipopt success
is downgraded to ``approximate`` with the reason in ``plan.message``.

Ipopt's return status maps to the plan status: Solve_Succeeded -> exact,
Solved_To_Acceptable_Level -> approximate, wall-time limit (or the budget's iteration cap) ->
timeout, anything else (infeasible, restoration failed, iteration limit) -> failed, with the most
violated constraint of the last iterate in the message and Ipopt's status in ``stats``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.symbolic import forward_kinematics_expr, inverse_dynamics_expr, static_torques_expr
from dynamics.trajectory import Trajectory
from planners.base import (
    Budget,
    Plan,
    Planner,
    PlannerOptionError,
    PlannerOptions,
    PlanStatus,
    get_planner,
    register_planner,
)
from planners.problem.obstacles import Box, Circle, Floor

if TYPE_CHECKING:
    from planners.problem import Problem

MODES = ("dynamic", "static")
SCHEMES = ("trapezoidal", "hermite_simpson")

# Ipopt return status -> plan status; anything not listed is a failure.
_IPOPT_STATUS = {
    "Solve_Succeeded": PlanStatus.EXACT,
    "Solved_To_Acceptable_Level": PlanStatus.APPROXIMATE,
    "Feasible_Point_Found": PlanStatus.APPROXIMATE,
    "Maximum_WallTime_Exceeded": PlanStatus.TIMEOUT,
    "Maximum_CpuTime_Exceeded": PlanStatus.TIMEOUT,
}


@dataclass(frozen=True)
class CollocationOptions(PlannerOptions):
    """Options of the ``collocation`` planner.

    Attributes:
        mode: ``"dynamic"`` (min integral ||W tau||^2 dt at fixed T) or ``"static"`` (path optimisation
            of the static objective).
        N: number of intervals (N+1 knots; Hermite-Simpson adds N midpoints).
        scheme: ``"hermite_simpson"`` (default, 4th order) or ``"trapezoidal"`` (dynamic mode only;
            the static mode always uses the trapezoid sum, the lattice planners' ruler).
        warm_start: name of a registered planner run first (e.g. ``"dijkstra"``); its path, resampled
            to N+1 points by arc length (and timed by a quintic law in arc length for the dynamic
            mode), is the initial guess. None: the straight joint-space line.
        warm_start_options: options of the warm-start planner, e.g. ``{"resolution_deg": 10}``.
        warm_start_fraction: share of the budget's time the warm-start planner may use, (0, 1).
        expand: expand CasADi's MX graph into SX before the solve. Faster evaluations, but the expansion
            (and the SX Hessian's construction) costs more than it saves for one solve in the dynamic
            mode: measured on thesis-lift (``collocation_timings``, quiet machine), N = 25 / 50 / 100,
            set-up 0.38 / 0.75 / 1.58 s with expand against 0.04 / 0.06 / 0.11 s without, Ipopt
            0.17 / 0.39 / 0.83 s against 0.23 / 0.52 / 1.09 s. In the static mode (smaller NLP, more
            iterations) the two break even at N = 50 and expand wins by ~20 % at N = 100. Off by default.
        tolerance: Ipopt ``tol`` (scaled problem: objective 1 at the initial guess, torques / tau_max).
        acceptable_tolerance: Ipopt ``acceptable_tol``.
        max_iterations: Ipopt ``max_iter`` (the budget's ``max_iterations`` overrides it).
        torque_margin: fraction of tau_max kept in reserve at the collocation points, so that the
            limits still hold between them.
        clearance_margin_m: extra clearance from obstacles at the collocation points, m.
        speed_margin: fraction of qd_max kept in reserve at the collocation points.
        elastic_weight: weight (per metre, on the objective scaled to 1 at the guess) of slacks that let
            the obstacle constraints give way during the solve (elastic mode); 0 (default) keeps them
            hard. Elastic mode makes a start through an obstacle well conditioned, but a link piercing a
            thin board pays only about half its thickness whatever it does, a plateau the optimiser can
            stay on (measured on ``shelf``): off by default. A solution with slack left is a collision,
            re-solved with a ten times larger weight within ``max_refinements``, else failed.
        max_refinements: when the dense check finds a limit broken between the collocation points
            (a link cutting an obstacle's corner, a torque peak), re-solve from the answer with the
            margins raised by the measured excess, at most this many times.
        acceleration_limits: also bound |qdd| by ``problem.qdd_max`` (dynamic mode).
        segment_checks: points inside every interval (at fractions j / (segment_checks + 1)) where the
            validity constraints (static torques, obstacles) are imposed as well as at the collocation
            points: on the straight segment (static mode) or on the scheme's interpolant (dynamic mode;
            Hermite-Simpson's midpoints are collocation points already).
        verify_samples: dense samples per interval for the verification and the output trajectory.
        verify_tolerance: allowed relative excess of |tau| over tau_max and |qd| over qd_max on the
            dense samples, and allowed max |tau residual| / max tau_max.
        ipopt_options: extra Ipopt options (names without the ``ipopt.`` prefix).
    """

    mode: str = "dynamic"
    N: int = 50
    scheme: str = "hermite_simpson"
    warm_start: str | None = None
    warm_start_options: dict[str, Any] = field(default_factory=dict)
    warm_start_fraction: float = 0.3
    expand: bool = False
    tolerance: float = 1e-6
    acceptable_tolerance: float = 1e-4
    max_iterations: int = 3000
    torque_margin: float = 1e-3
    clearance_margin_m: float = 1e-3
    acceleration_limits: bool = False
    speed_margin: float = 0.0
    elastic_weight: float = 0.0
    max_refinements: int = 2
    segment_checks: int = 1
    verify_samples: int = 10
    verify_tolerance: float = 0.02
    ipopt_options: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        if not isinstance(self.N, int) or isinstance(self.N, bool) or self.N < 2:
            raise ValueError(f"N must be an integer >= 2, got {self.N!r}")
        if self.warm_start is not None and not isinstance(self.warm_start, str):
            raise ValueError(f"warm_start must be a planner name or None, got {self.warm_start!r}")
        if not isinstance(self.warm_start_options, dict):
            raise ValueError(f"warm_start_options must be a dict, got {self.warm_start_options!r}")
        if not (0 < self.warm_start_fraction < 1):
            raise ValueError(f"warm_start_fraction must be in (0, 1), got {self.warm_start_fraction!r}")
        for name in ("tolerance", "acceptable_tolerance", "verify_tolerance"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (0 <= self.torque_margin < 1):
            raise ValueError(f"torque_margin must be in [0, 1), got {self.torque_margin!r}")
        if not (self.elastic_weight >= 0):
            raise ValueError(f"elastic_weight must be >= 0, got {self.elastic_weight!r}")
        if not (0 <= self.speed_margin < 1):
            raise ValueError(f"speed_margin must be in [0, 1), got {self.speed_margin!r}")
        if not isinstance(self.max_refinements, int) or self.max_refinements < 0:
            raise ValueError(f"max_refinements must be an integer >= 0, got {self.max_refinements!r}")
        if not (self.clearance_margin_m >= 0):
            raise ValueError(f"clearance_margin_m must be >= 0, got {self.clearance_margin_m!r}")
        if not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ValueError(f"max_iterations must be a positive integer, got {self.max_iterations!r}")
        if not isinstance(self.segment_checks, int) or self.segment_checks < 0:
            raise ValueError(f"segment_checks must be an integer >= 0, got {self.segment_checks!r}")
        if not isinstance(self.verify_samples, int) or self.verify_samples < 2:
            raise ValueError(f"verify_samples must be an integer >= 2, got {self.verify_samples!r}")
        if self.ipopt_options is not None and not isinstance(self.ipopt_options, dict):
            raise ValueError(f"ipopt_options must be a dict or None, got {self.ipopt_options!r}")
        if self.warm_start is not None:
            # fail at construction, with the registry's message, on an unknown planner or bad options
            get_planner(self.warm_start, **self.warm_start_options)


@register_planner
class CollocationPlanner(Planner):
    """CasADi/Ipopt direct collocation: static path optimisation or min integral tau^2 dt at fixed T.

    ``produces_trajectory`` is set per instance: True in dynamic mode (``plan.trajectory`` is the
    densely sampled optimal trajectory, which the evaluator scores as it is), False in static mode
    (the waypoints are timed by the common fixed-T law like any other path).
    """

    name = "collocation"
    Options = CollocationOptions
    supports_max_iterations = True  # Budget.max_iterations is Ipopt's max_iter

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self.produces_trajectory = self.options.mode == "dynamic"

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        t_start = time.perf_counter()
        deadline = budget.deadline(t_start)
        opt: CollocationOptions = self.options  # type: ignore[assignment]
        stats: dict[str, Any] = {"mode": opt.mode, "scheme": opt.scheme if opt.mode == "dynamic" else "trapezoid",
                                 "N": opt.N, "expand": opt.expand}
        notes: list[str] = []

        # ---- initial guess: straight line, or the warm-start planner's path
        path = np.stack([problem.start, problem.goal])
        stats["warm_start"] = opt.warm_start
        if opt.warm_start is not None:
            wb = Budget(time_limit_s=budget.time_limit_s * opt.warm_start_fraction, seed=budget.seed,
                        verbose=budget.verbose)
            t0 = time.perf_counter()
            wplan = get_planner(opt.warm_start, **opt.warm_start_options).plan(problem, wb)
            stats["warm_start_time_s"] = time.perf_counter() - t0
            stats["warm_start_status"] = wplan.status.value
            stats["warm_start_cost"] = float(wplan.cost)
            stats["warm_start_stats"] = dict(wplan.stats)
            if wplan.solved and wplan.waypoints is not None and len(wplan.waypoints) >= 2:
                path = np.asarray(wplan.waypoints, dtype=float)
                stats["warm_start_static_cost"] = problem.path_static_cost(path)
            else:
                notes.append(f"warm start {opt.warm_start!r} gave {wplan.status.value}"
                             f"{': ' + wplan.message if wplan.message else ''}; started from the straight line")
        stats["initial_guess"] = "warm_start" if "warm_start_static_cost" in stats else "straight_line"

        if opt.mode == "static" and np.allclose(problem.start, problem.goal, atol=1e-12, rtol=0):
            wp = np.stack([problem.start, problem.goal])
            stats.update(ipopt_status="not_run", iterations=0, solve_time_s=time.perf_counter() - t_start)
            return Plan(PlanStatus.EXACT, waypoints=wp, cost=problem.path_static_cost(wp), stats=stats,
                        message="start equals goal")

        # ---- build, solve, verify; when the dense check finds the limits broken between the
        # collocation points, tighten the margins by what was measured and re-solve from the answer
        attempts: list[dict[str, Any]] = []
        stats["attempts"] = attempts
        x0 = None
        guess = None
        run_opt = opt
        plan: Plan | None = None
        for attempt in range(opt.max_refinements + 1):
            t0 = time.perf_counter()
            nlp = _build(problem, run_opt, path, guess)
            if x0 is not None and len(x0) == nlp.nx:
                nlp.x0 = np.clip(x0, nlp.lbx, nlp.ubx)
            build_s = time.perf_counter() - t0
            stats["build_time_s"] = stats.get("build_time_s", 0.0) + build_s
            stats["n_variables"] = nlp.nx
            stats["n_constraints"] = nlp.ng
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                if plan is not None:  # keep the last verified-or-not answer
                    break
                stats["solve_time_s"] = time.perf_counter() - t_start
                return Plan(PlanStatus.TIMEOUT, stats=stats,
                            message="the time budget was spent before Ipopt started (warm start and NLP build)")
            res = _solve(nlp, run_opt, budget, remaining,
                         warm=stats["initial_guess"] == "warm_start" or attempt > 0)
            _merge_solver_stats(stats, res.stats)
            attempts.append({"ipopt_status": res.return_status, "iterations": res.iterations,
                             "ipopt_time_s": res.stats.get("ipopt_time_s", 0.0), "build_time_s": build_s,
                             "clearance_margin_m": run_opt.clearance_margin_m,
                             "torque_margin": run_opt.torque_margin, "speed_margin": run_opt.speed_margin})
            status = _IPOPT_STATUS.get(res.return_status, PlanStatus.FAILED)
            if res.return_status == "Maximum_Iterations_Exceeded" and budget.max_iterations is not None:
                status = PlanStatus.TIMEOUT
            if res.return_status == "Search_Direction_Becomes_Too_Small" and res.violation <= 1e-6:
                status = PlanStatus.APPROXIMATE
            if not status.solved:
                if plan is not None:  # a refinement failed: keep the previous answer, say so
                    plan.message = "; ".join(m for m in (plan.message, f"refinement {attempt} ended with "
                                                         f"{res.return_status}") if m)
                    break
                stats["solve_time_s"] = time.perf_counter() - t_start
                reason = nlp.diagnose(res.x, res.g)
                what = "ran out of time" if status is PlanStatus.TIMEOUT else "found no feasible optimum"
                msg = f"Ipopt {what} ({res.return_status}, {res.iterations} iterations)"
                if reason:
                    msg += f"; at the last iterate: {reason}"
                if status is PlanStatus.FAILED and opt.warm_start is None and not problem.path_valid(path):
                    msg += ("; the straight-line initial guess is itself invalid, and a local method may not "
                            "find its way out: try a global planner's path as the start (warm_start='dijkstra')")
                return Plan(status, stats=stats, message="; ".join([msg, *notes]))
            finish = _finish_static if opt.mode == "static" else _finish_dynamic
            plan = finish(problem, run_opt, nlp, res, status, dict(stats))
            tighter = _tightened(run_opt, plan.stats)
            if plan.stats.get("verified") or tighter is None or attempt == opt.max_refinements:
                break
            # re-solve from this answer (the separating lines too when the layout is unchanged)
            if opt.mode == "static":
                path = nlp.block(res.x, "q").T
            else:
                guess = (nlp.block(res.x, "q"), nlp.block(res.x, "qd"), nlp.block(res.x, "qdd"))
            x0 = res.x if tighter.segment_checks == run_opt.segment_checks else None
            run_opt = tighter
        assert plan is not None
        if float(plan.stats.get("elastic_slack_m", 0.0)) > _SLACK_TOL_M:
            # the local optimum goes through an obstacle: not a path at all
            plan = Plan(PlanStatus.FAILED, stats=plan.stats, message="Ipopt found no collision-free optimum: "
                        + nlp.diagnose_slack(res.x) + "; " + plan.message)
        stats.update({k: v for k, v in plan.stats.items() if k not in stats or k in _FINISH_KEYS})
        plan.stats = stats
        stats["refinements"] = len(attempts) - 1
        if notes:
            plan.message = "; ".join([m for m in (plan.message, *notes) if m])
        stats["solve_time_s"] = time.perf_counter() - t_start
        return plan


# keys the finishing step writes (they replace those of an earlier attempt)
_FINISH_KEYS = ("verified", "dense_valid", "tau_residual_Nm", "tau_residual_rel", "dynamic_cost_dense",
                "dynamic_cost_nlp", "dense_torque_excess", "dense_static_torque_excess", "dense_speed_excess",
                "dense_min_clearance_m", "bound_clip_rad", "static_cost", "static_cost_exact",
                "segment_length_rad", "spacing_residual_rad", "objective", "constraint_violation",
                "ipopt_status", "elastic_slack_m")


def _merge_solver_stats(stats: dict[str, Any], new: dict[str, Any]) -> None:
    """Add one Ipopt run's figures to the running totals (times and counts add up, the rest is the last)."""
    for k, v in new.items():
        if k in ("iterations", "ipopt_time_s", "solver_setup_time_s") and k in stats:
            stats[k] += v
        elif k in ("eval_time_s", "n_eval") and k in stats:
            stats[k] = {kk: stats[k].get(kk, 0) + vv for kk, vv in v.items()}
        else:
            stats[k] = v
    if stats.get("ipopt_time_s"):
        stats["eval_share"] = sum(stats.get("eval_time_s", {}).values()) / stats["ipopt_time_s"]


def _tightened(opt: CollocationOptions, st: dict[str, Any]) -> CollocationOptions | None:
    """Options with the margins raised by what the dense check measured, or None if nothing can help."""
    changes: dict[str, Any] = {}
    depth = -float(st.get("dense_min_clearance_m", np.inf))
    if np.isfinite(depth) and depth > -opt.clearance_margin_m / 2:
        # a link cut an obstacle between the check points: check more finely (and a little wider)
        changes["segment_checks"] = 2 * opt.segment_checks + 1
        changes["clearance_margin_m"] = opt.clearance_margin_m + 0.5 * max(depth, 0.0)
    excess = max(float(st.get("dense_torque_excess", -1.0)), float(st.get("dense_static_torque_excess", -1.0)))
    if excess > 0:
        changes["torque_margin"] = min(opt.torque_margin + 1.5 * excess + 1e-3, 0.5)
    if float(st.get("elastic_slack_m", 0.0)) > _SLACK_TOL_M and opt.elastic_weight > 0:
        changes["elastic_weight"] = 10 * opt.elastic_weight
    sp = float(st.get("dense_speed_excess", -1.0))
    if sp > opt.verify_tolerance:
        changes["speed_margin"] = min(opt.speed_margin + 1.5 * sp, 0.5)
    if not changes or st.get("verified"):
        return None
    return dataclasses.replace(opt, **changes)


# ====================================================================== NLP construction


@dataclass
class _Group:
    """A block of constraints, for reporting which one is violated (rows x cols, physical scale)."""

    name: str
    start: int
    rows: int
    cols: int
    scale: float | np.ndarray  # multiply the scaled violation by this to get physical units
    unit: str
    row_label: str  # "joint", "link", ...
    col_times: np.ndarray | None  # time (s) or path fraction of each column


@dataclass
class _NLP:
    """The NLP in nlpsol form plus what is needed to read its solution."""

    x: Any
    f: Any
    g: Any
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x0: np.ndarray
    blocks: dict[str, tuple[int, int, int]]  # name -> (offset, rows, cols)
    groups: list[_Group]
    f_scale: float  # physical objective = f_scale * f
    extra: dict[str, Any]

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    def block(self, xval: np.ndarray, name: str) -> np.ndarray:
        off, r, c = self.blocks[name]
        return np.asarray(xval[off:off + r * c]).reshape(c, r).T  # column-major, as CasADi

    def diagnose(self, xval: np.ndarray | None, gval: np.ndarray | None) -> str:
        """The worst violated constraint group at an iterate, in words and physical units."""
        if xval is None or gval is None or len(self.groups) == 0:
            return ""
        viol = np.maximum(np.maximum(self.lbg - gval, gval - self.ubg), 0.0)
        worst, worst_v = None, 0.0
        for grp in self.groups:
            v = viol[grp.start:grp.start + grp.rows * grp.cols].reshape(grp.cols, grp.rows).T
            scale = np.asarray(grp.scale, dtype=float).reshape(-1, 1) if np.ndim(grp.scale) else grp.scale
            vp = v * scale
            if vp.size and vp.max() > worst_v:
                i, j = np.unravel_index(int(np.argmax(vp)), vp.shape)
                worst_v = float(vp[i, j])
                worst = (grp, int(i), int(j), int(np.sum(v > 1e-6)))
        bound = self._bound_violation(xval)
        if worst is None or worst_v < 1e-6:
            return bound
        grp, i, j, count = worst
        where = ""
        if grp.col_times is not None and j < len(grp.col_times):
            where = (f" at t = {grp.col_times[j]:.3f} s" if self.extra.get("timed")
                     else f" {100 * grp.col_times[j]:.0f} % along the path")
        label = f"{grp.row_label} {i + 1}" if grp.rows > 1 or grp.row_label == "joint" else grp.row_label
        return (f"the {grp.name} is broken ({label}{where}) by {worst_v:.4g} {grp.unit}, "
                f"{count} such constraint(s) in all" + (f"; {bound}" if bound else ""))

    def diagnose_slack(self, xval: np.ndarray) -> str:
        """Which link goes through which obstacle, by how much, where (elastic mode)."""
        worst = max((k for k in self.blocks if k.startswith("slack_")), key=lambda k: np.max(self.block(xval, k)),
                    default=None)
        if worst is None:
            return ""
        v = self.block(xval, worst)[0]
        _, o, li = worst.split("_")
        return f"link {int(li[1:]) + 1} passes through obstacle {int(o[1:]) + 1} by up to {np.max(v):.3g} m"

    def _bound_violation(self, xval: np.ndarray) -> str:
        v = np.maximum(np.maximum(self.lbx - xval, xval - self.ubx), 0.0)
        return f"variable bounds violated by {v.max():.3g}" if v.max() > 1e-6 else ""


class _Builder:
    """Decision vector and constraint bookkeeping over one MX symbol."""

    def __init__(self) -> None:
        self.specs: list[tuple[str, int, int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.size = 0
        self.cons: list[tuple[Any, np.ndarray, np.ndarray]] = []
        self.gsize = 0
        self.groups: list[_Group] = []
        self.blocks: dict[str, tuple[int, int, int]] = {}

    def var(self, name: str, rows: int, cols: int, lb: Any, ub: Any, x0: Any) -> tuple[int, int, int]:
        shape = (rows, cols)
        lb, ub, x0 = (np.broadcast_to(np.asarray(v, dtype=float), shape).copy() for v in (lb, ub, x0))
        self.specs.append((name, rows, cols, lb, ub, x0))
        self.blocks[name] = (self.size, rows, cols)
        self.size += rows * cols
        return self.blocks[name]

    def make_x(self) -> Any:
        import casadi as ca

        self.x = ca.MX.sym("x", self.size)
        return self.x

    def get(self, name: str) -> Any:
        import casadi as ca

        off, r, c = self.blocks[name]
        return ca.reshape(self.x[off:off + r * c], r, c)

    def con(self, expr: Any, lb: Any, ub: Any, name: str = "", scale: Any = 1.0, unit: str = "",
            row_label: str = "", col_times: np.ndarray | None = None) -> None:
        import casadi as ca

        r, c = expr.shape
        lb = np.broadcast_to(np.asarray(lb, dtype=float).reshape(-1, 1) if np.ndim(lb) == 1 else lb, (r, c))
        ub = np.broadcast_to(np.asarray(ub, dtype=float).reshape(-1, 1) if np.ndim(ub) == 1 else ub, (r, c))
        self.cons.append((ca.vec(expr), lb.T.reshape(-1), ub.T.reshape(-1)))
        if name:
            self.groups.append(_Group(name, self.gsize, r, c, scale, unit, row_label, col_times))
        self.gsize += r * c

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lbx = np.concatenate([s[3].T.reshape(-1) for s in self.specs])
        ubx = np.concatenate([s[4].T.reshape(-1) for s in self.specs])
        x0 = np.concatenate([s[5].T.reshape(-1) for s in self.specs])
        return lbx, ubx, x0

    def g(self) -> tuple[Any, np.ndarray, np.ndarray]:
        import casadi as ca

        if not self.cons:
            return ca.MX(0, 1), np.zeros(0), np.zeros(0)
        return (ca.vertcat(*[c[0] for c in self.cons]), np.concatenate([c[1] for c in self.cons]),
                np.concatenate([c[2] for c in self.cons]))


def _functions(problem: Problem) -> dict[str, Any]:
    """CasADi Functions of one configuration, from the foundation's symbolic forms (SX inside)."""
    import casadi as ca

    arm = problem.arm
    n = arm.n
    q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
    pts = forward_kinematics_expr(arm, q)
    P = ca.vertcat(ca.horzcat(*[ca.SX(p[0]) if isinstance(p[0], float) else p[0] for p in pts]),
                   ca.horzcat(*[ca.SX(p[1]) if isinstance(p[1], float) else p[1] for p in pts]))
    return {
        "rnea": ca.Function("rnea", [q, qd, qdd], [inverse_dynamics_expr(arm, q, qd, qdd)]),
        "static": ca.Function("tau_g", [q], [static_torques_expr(arm, q)]),
        "fk": ca.Function("fk", [q], [ca.vec(P.T)]),  # [x_0..x_n, y_0..y_n]
    }


def _build(problem: Problem, opt: CollocationOptions, path: np.ndarray,
           guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> _NLP:
    """The NLP of the options' mode, initialised from ``path`` (timed by the fixed-T law in dynamic
    mode) or, dynamic mode, from ``guess`` = (q, qd, qdd) at the collocation columns, each (n, K)."""
    if opt.mode == "static":
        return _build_static(problem, opt, path)
    return _build_dynamic(problem, opt, path, guess)


def _torque_constraints(b: _Builder, fun: Any, args: list[Any], problem: Problem, opt: CollocationOptions,
                        name: str, col_times: np.ndarray, free_ends: bool = False) -> None:
    """|tau_j| <= (1 - margin) tau_max_j at every column (no margin at the two end columns if free_ends:
    the start and goal are given, and a margin there could make the problem infeasible)."""
    tau_max = problem.tau_max
    tau = fun(*args)
    K = tau.shape[1]
    lim = np.full((problem.n, K), 1.0 - opt.torque_margin)
    if free_ends:
        lim[:, [0, -1]] = 1.0
    b.con(tau / np.tile(tau_max.reshape(-1, 1), (1, K)), -lim, lim, name=name, scale=tau_max,
          unit="N·m", row_label="joint", col_times=col_times)


def _separating_guess(a: np.ndarray, b: np.ndarray, ob: Any, verts: np.ndarray, rad: float,
                      arm_r: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial separating lines (unit normal (K, 2), offset (K,)) for segments a-b (K, 2)."""
    if isinstance(ob, Circle):
        c = verts[0]
        ab = b - a
        denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
        t = np.clip(np.sum((c - a) * ab, axis=-1) / denom, 0.0, 1.0)
        p = a + t[:, None] * ab
        d = p - c
    else:
        lo, hi = verts[0], verts[2]
        s = np.linspace(0.0, 1.0, 21)
        pts = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]  # (K, 21, 2)
        cl = np.clip(pts, lo, hi)
        dist = np.linalg.norm(pts - cl, axis=-1)
        j = np.argmin(dist, axis=1)
        idx = np.arange(len(a))
        d = pts[idx, j] - cl[idx, j]
        inside = dist[idx, j] < 1e-9
        d[inside] = ((a + b) / 2 - (lo + hi) / 2)[inside]
    norm = np.linalg.norm(d, axis=-1)
    fallback = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], axis=-1)
    d = np.where((norm < 1e-12)[:, None], fallback, d)
    nrm = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-18)
    arm_side = np.minimum(np.sum(nrm * a, axis=-1), np.sum(nrm * b, axis=-1)) - arm_r
    ob_side = np.max(nrm @ verts.T, axis=-1) + rad
    # start inside ||n|| <= 1, not on it: an interior-point method must not begin on a constraint
    nrm = 0.9 * nrm
    arm_side = np.minimum(np.sum(nrm * a, axis=-1), np.sum(nrm * b, axis=-1)) - 0.9 * arm_r
    ob_side = np.max(nrm @ verts.T, axis=-1) + 0.9 * rad
    return nrm, (arm_side + ob_side) / 2


def _build_dynamic(problem: Problem, opt: CollocationOptions, path: np.ndarray,
                   guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> _NLP:
    import casadi as ca

    fns = _functions(problem)
    n, N, T = problem.n, opt.N, float(problem.duration_s)
    if not (T > 0):
        raise PlannerOptionError(f"problem.duration_s must be > 0 for the dynamic mode, got {T!r}")
    hs = opt.scheme == "hermite_simpson"
    K = 2 * N + 1 if hs else N + 1
    h = T / N
    times = np.linspace(0.0, T, K)
    qg, qdg, qddg = _timed_guess(path, T, times) if guess is None else guess
    # validity checks: the inner collocation columns and segment_checks points inside every interval
    # (the end columns are fixed and were checked valid before the solve: constraints there would be
    # constant rows, and could not take a margin)
    chk = [j / (opt.segment_checks + 1) for j in range(1, opt.segment_checks + 1)]
    chk = [fr for fr in chk if not (hs and abs(fr - 0.5) < 1e-12)]
    tk = times[::2] if hs else times
    chk_times = np.concatenate([times[1:-1], *[tk[:-1] + fr * h for fr in chk]])
    kg = [_knots(x, hs) for x in (qg, qdg, qddg)]
    chk_guess = np.hstack([qg[:, 1:-1], *[_quintic_at(*kg, fr, h) for fr in chk]])

    b = _Builder()
    qlb = np.tile(problem.q_min.reshape(-1, 1), (1, K))
    qub = np.tile(problem.q_max.reshape(-1, 1), (1, K))
    qlb[:, 0] = qub[:, 0] = problem.start
    qlb[:, -1] = qub[:, -1] = problem.goal
    vmax = np.full(n, np.inf) if problem.qd_max is None else problem.qd_max * (1.0 - opt.speed_margin)
    vlb, vub = np.tile(-vmax.reshape(-1, 1), (1, K)), np.tile(vmax.reshape(-1, 1), (1, K))
    vlb[:, [0, -1]] = vub[:, [0, -1]] = 0.0
    amax = problem.qdd_max if (opt.acceleration_limits and problem.qdd_max is not None) else np.full(n, np.inf)
    b.var("q", n, K, qlb, qub, np.clip(qg, qlb, qub))
    b.var("qd", n, K, vlb, vub, np.clip(qdg, vlb, vub))
    b.var("qdd", n, K, -amax.reshape(-1, 1), amax.reshape(-1, 1), np.clip(qddg, -amax[:, None], amax[:, None]))
    sep_specs = _separating_variables(b, problem, opt, chk_guess.T)
    b.make_x()
    Q, QD, QDD = b.get("q"), b.get("qd"), b.get("qdd")

    # collocation defects
    if hs:
        f_q, f_v = QD, QDD
        ik, ic, ik1 = slice(0, K - 2, 2), slice(1, K - 1, 2), slice(2, K, 2)
        for X, F, nm in ((Q, f_q, "q"), (QD, f_v, "qd")):
            b.con(X[:, ic] - (X[:, ik] + X[:, ik1]) / 2 - h / 8 * (F[:, ik] - F[:, ik1]), 0.0, 0.0)
            b.con(X[:, ik1] - X[:, ik] - h / 6 * (F[:, ik] + 4 * F[:, ic] + F[:, ik1]), 0.0, 0.0,
                  name=f"collocation defect ({nm})", unit="rad" if nm == "q" else "rad/s", row_label="joint",
                  col_times=times[2::2])
        wq = np.zeros(K)
        wq[0:K - 2:2] += h / 6
        wq[1:K - 1:2] += 4 * h / 6
        wq[2:K:2] += h / 6
    else:
        for X, F, nm in ((Q, QD, "q"), (QD, QDD, "qd")):
            b.con(X[:, 1:] - X[:, :-1] - h / 2 * (F[:, 1:] + F[:, :-1]), 0.0, 0.0,
                  name=f"collocation defect ({nm})", unit="rad" if nm == "q" else "rad/s", row_label="joint",
                  col_times=times[1:])
        wq = np.full(K, h)
        wq[[0, -1]] = h / 2

    # joint and speed bounds between the knots too, on the output trajectory (the quintic Hermite
    # interpolant of the knots' q, qd, qdd): it is linear in the variables, so these are cheap linear
    # constraints, and they stop the polynomial overshooting a bound it meets at the knots (a speed
    # limit reached with nonzero acceleration, say)
    kv = [_knots(x, hs) for x in (Q, QD, QDD)]
    fracs = [k / 8 for k in range(1, 8)]
    for deriv, lo, hi, nm in ((0, problem.q_min, problem.q_max, "joint bound (between knots)"),
                              (1, -vmax, vmax, "speed limit (between knots)")):
        if not np.all(np.isfinite(np.concatenate([lo, hi]))):
            continue
        inner = ca.horzcat(*[_quintic_at(*kv, fr, h, deriv) for fr in fracs])
        b.con(inner, lo, hi, name=nm, unit="rad" if deriv == 0 else "rad/s", row_label="joint")
    rnea_map = fns["rnea"].map(K)
    TAU = rnea_map(Q, QD, QDD)
    _torque_constraints(b, lambda *a: TAU, [], problem, opt, "torque limit", times, free_ends=True)
    Qchk = ca.horzcat(Q[:, 1:-1], *[_quintic_at(*kv, fr, h) for fr in chk])
    nchk = Qchk.shape[1]
    _torque_constraints(b, fns["static"].map(nchk), [Qchk], problem, opt, "static torque limit", chk_times)
    penalty = _add_obstacles(b, fns["fk"].map(nchk), Qchk, problem, opt, sep_specs, chk_times)

    W = problem.torque_weight.reshape(-1, 1)
    rate = ca.sum1((W * TAU) ** 2)  # (1, K)
    f_phys = ca.mtimes(rate, wq.reshape(-1, 1))
    lbx, ubx, x0 = b.bounds()
    f_ref = _reference_value(b.x, f_phys, x0, fallback=T * float(np.sum((problem.torque_weight *
                                                                          problem.tau_max) ** 2)))
    g, lbg, ubg = b.g()
    return _NLP(b.x, f_phys / f_ref + penalty, g, lbx, ubx, lbg, ubg, x0, b.blocks, b.groups, f_ref,
                {"f_phys": ca.Function("f_phys", [b.x], [f_phys]), "times": times, "K": K, "h": h, "hs": hs,
                 "timed": True, "quad_weights": wq})


def _knots(X: Any, hs: bool) -> Any:
    """The knot columns of a collocation matrix (every other column for Hermite-Simpson)."""
    return X[:, ::2] if hs else X


def _quintic_at(Q: Any, QD: Any, QDD: Any, s: float, h: float, deriv: int = 0) -> Any:
    """The quintic Hermite interpolant of knot values (q, qd, qdd), each (n, N+1), at fraction s of every
    interval: (n, N) values of q (deriv 0), qd (1) or qdd (2). Linear in the knot values; works on
    numpy arrays and CasADi matrices alike."""
    basis = (
        (1 - 10 * s**3 + 15 * s**4 - 6 * s**5, -30 * s**2 + 60 * s**3 - 30 * s**4, -60 * s + 180 * s**2 - 120 * s**3),
        (s - 6 * s**3 + 8 * s**4 - 3 * s**5, 1 - 18 * s**2 + 32 * s**3 - 15 * s**4, -36 * s + 96 * s**2 - 60 * s**3),
        (0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5, s - 4.5 * s**2 + 6 * s**3 - 2.5 * s**4,
         1 - 9 * s + 18 * s**2 - 10 * s**3),
        (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3),
        (-4 * s**3 + 7 * s**4 - 3 * s**5, -12 * s**2 + 28 * s**3 - 15 * s**4, -24 * s + 84 * s**2 - 60 * s**3),
        (0.5 * s**3 - s**4 + 0.5 * s**5, 1.5 * s**2 - 4 * s**3 + 2.5 * s**4, 3 * s - 12 * s**2 + 10 * s**3),
    )
    H = [bf[deriv] for bf in basis]
    v = (H[0] * Q[:, :-1] + H[1] * h * QD[:, :-1] + H[2] * h**2 * QDD[:, :-1]
         + H[3] * Q[:, 1:] + H[4] * h * QD[:, 1:] + H[5] * h**2 * QDD[:, 1:])
    return v / h**deriv


def _build_static(problem: Problem, opt: CollocationOptions, path: np.ndarray) -> _NLP:
    import casadi as ca

    fns = _functions(problem)
    n, N, m = problem.n, opt.N, opt.segment_checks
    length = _arc_length(path)
    qg = _resample(path, np.linspace(0.0, length[-1], N + 1))
    seg0 = float(np.mean(np.linalg.norm(np.diff(qg, axis=0), axis=1)))
    # check columns: every knot and m interior points of every segment, in path order
    Kc = N * (m + 1) + 1
    r = np.arange(m + 1) / (m + 1)
    colg = np.vstack([(qg[:-1, None, :] + r[None, :, None] * (qg[1:] - qg[:-1])[:, None, :]).reshape(-1, n),
                      qg[-1:]])
    frac = np.linspace(0.0, 1.0, Kc)

    b = _Builder()
    qlb = np.tile(problem.q_min.reshape(-1, 1), (1, N + 1))
    qub = np.tile(problem.q_max.reshape(-1, 1), (1, N + 1))
    qlb[:, 0] = qub[:, 0] = problem.start
    qlb[:, -1] = qub[:, -1] = problem.goal
    b.var("q", n, N + 1, qlb, qub, np.clip(qg.T, qlb, qub))
    sep_specs = _separating_variables(b, problem, opt, colg[1:-1])  # the fixed ends are not constrained
    b.make_x()
    Q = b.get("q")
    D = Q[:, 1:] - Q[:, :-1]
    D2 = ca.sum1(D * D)  # (1, N) squared segment lengths
    s_ref = max(seg0, 1e-6)
    # equal spacing as neighbour equalities (banded), not one shared length variable: a shared
    # variable couples every point through the objective and made the KKT factorisation fill in
    b.con((D2[:, 1:] - D2[:, :-1]) / s_ref**2, 0.0, 0.0, name="equal spacing", scale=s_ref**2,
          unit="rad^2", row_label="segment", col_times=np.linspace(0, 1, N - 1))
    Qc = ca.horzcat(*[Q[:, :-1] + float(t) * D for t in r])  # (n, N(m+1)), grouped by fraction
    order = np.argsort(np.concatenate([np.arange(N) * (m + 1) + j for j in range(m + 1)]), kind="stable")
    Qc = ca.horzcat(Qc[:, [int(i) for i in order]], Q[:, -1])  # path order, as colg
    _torque_constraints(b, fns["static"].map(Kc - 2), [Qc[:, 1:-1]], problem, opt, "static torque limit",
                        frac[1:-1])
    penalty = _add_obstacles(b, fns["fk"].map(Kc - 2), Qc[:, 1:-1], problem, opt, sep_specs, frac[1:-1])

    W = problem.torque_weight.reshape(-1, 1)
    TAUG = fns["static"].map(N + 1)(Q)
    rate = ca.sum1((W * TAUG) ** 2) + problem.length_weight  # (1, N+1)
    seg_len = ca.sqrt(D2 + 1e-12 * s_ref**2)
    f_phys = ca.sum2(seg_len * (rate[:, :-1] + rate[:, 1:]) / 2)
    lbx, ubx, x0 = b.bounds()
    f_ref = _reference_value(b.x, f_phys, x0, fallback=float(np.sum((problem.torque_weight *
                                                                     problem.tau_max) ** 2)) * length[-1])
    g, lbg, ubg = b.g()
    return _NLP(b.x, f_phys / f_ref + penalty, g, lbx, ubx, lbg, ubg, x0, b.blocks, b.groups, f_ref,
                {"f_phys": ca.Function("f_phys", [b.x], [f_phys]), "K": Kc, "timed": False})


def _separating_variables(b: _Builder, problem: Problem, opt: CollocationOptions,
                          cols: np.ndarray) -> list[tuple[int, int, str]]:
    """One separating line (n_x, n_y, c) per circle/box, link and check column, initialised from the
    guess configurations ``cols`` (K, n); returns (obstacle index, link index, block name)."""
    specs = []
    if not any(not isinstance(ob, Floor) for ob in problem.obstacles):
        return specs
    arm_r = problem.link_radius_m + opt.clearance_margin_m
    pts = problem.arm.joint_positions(cols)  # (K, n+1, 2)
    for k, ob in enumerate(problem.obstacles):
        if isinstance(ob, Floor):
            continue
        verts, rad = _verts(ob)
        for i in range(problem.n):
            a, e = pts[:, i, :], pts[:, i + 1, :]
            nrm, c0 = _separating_guess(a, e, ob, verts, rad, arm_r)
            name = f"sep_o{k}_l{i}"
            # no bounds on n: ||n||^2 <= 1 bounds it, and redundant bounds at +-1 would be active
            b.var(name, 3, len(cols), -np.inf, np.inf, np.vstack([nrm.T, c0[None, :]]))
            if opt.elastic_weight > 0:
                half_gap = np.minimum(np.sum(nrm * a, axis=-1), np.sum(nrm * e, axis=-1)) - c0 - 0.9 * arm_r
                b.var(f"slack_o{k}_l{i}", 1, len(cols), 0.0, np.inf, np.maximum(-half_gap, 0.0)[None, :] + 1e-3)
            specs.append((k, i, name))
    return specs


def _verts(ob: Any) -> tuple[np.ndarray, float]:
    if isinstance(ob, Circle):
        return np.asarray(ob.center_m, dtype=float).reshape(1, 2), float(ob.radius_m)
    if isinstance(ob, Box):
        lo, hi = np.asarray(ob.min_m, dtype=float), np.asarray(ob.max_m, dtype=float)
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]), 0.0
    raise PlannerOptionError(f"collocation cannot handle obstacle kind {getattr(ob, 'kind', ob)!r}")


def _add_obstacles(b: _Builder, fk_map: Any, Qc: Any, problem: Problem, opt: CollocationOptions,
                   sep_specs: list[tuple[int, int, str]], col_times: np.ndarray) -> Any:
    """Floor (linear in the joint positions) and separating-line constraints at every column of Qc.

    Returns the elastic penalty: opt.elastic_weight times the sum of the separating constraints'
    slacks (m), to be added to the scaled objective (0 without circles and boxes).
    """
    import casadi as ca

    penalty = ca.MX(0)
    if not problem.obstacles:
        return penalty
    n = problem.n
    P = fk_map(Qc)  # (2(n+1), K): rows x_0..x_n, y_0..y_n
    arm_r = problem.link_radius_m + opt.clearance_margin_m
    for k, ob in enumerate(problem.obstacles):
        if isinstance(ob, Floor):
            b.con(P[n + 2:2 * n + 2, :], ob.height_m + arm_r, np.inf, name=f"clearance to the floor (obstacle {k + 1})",
                  unit="m", row_label="joint", col_times=col_times)
    for k, i, name in sep_specs:
        ob = problem.obstacles[k]
        verts, rad = _verts(ob)
        S = b.get(name)
        nx_, ny_, c_ = S[0, :], S[1, :], S[2, :]
        ax, ay = P[i, :], P[n + 1 + i, :]
        bx, by = P[i + 1, :], P[n + 2 + i, :]
        # elastic mode: both sides may give way by a penalised slack sigma >= 0, so the constraints can
        # always be met and their multipliers stay below the weight; an infeasible start (a straight
        # line through a box) otherwise drove the multipliers, and Ipopt's Hessian regularisation, to
        # 1e15 in the static mode. sigma = 0 at a valid answer (checked after the solve).
        sig = b.get(f"slack_o{k}_l{i}") if opt.elastic_weight > 0 else 0.0
        if opt.elastic_weight > 0:
            penalty = penalty + opt.elastic_weight * ca.sum2(sig)
        b.con(nx_ * nx_ + ny_ * ny_, -np.inf, 1.0)
        b.con(ca.vertcat(nx_ * ax + ny_ * ay - c_ + sig, nx_ * bx + ny_ * by - c_ + sig), arm_r, np.inf,
              name=f"clearance of link {i + 1} to obstacle {k + 1} ({ob.kind})", unit="m", row_label="link end",
              col_times=col_times)
        b.con(ca.vertcat(*[c_ - nx_ * v[0] - ny_ * v[1] + sig for v in verts]), rad, np.inf)
    return penalty


def _reference_value(x: Any, f: Any, x0: np.ndarray, fallback: float) -> float:
    """Objective value at the initial guess, to scale the objective to about 1."""
    import casadi as ca

    try:
        v = float(ca.Function("f0", [x], [f])(x0))
    except RuntimeError:
        v = float("nan")
    if not (np.isfinite(v) and v > 1e-9 * max(fallback, 1e-300)):
        v = fallback
    return max(v, 1e-12)


# ====================================================================== solve


@dataclass
class _Result:
    return_status: str
    x: np.ndarray | None
    g: np.ndarray | None
    f: float
    iterations: int
    violation: float
    stats: dict[str, Any]


_EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


def _solve(nlp: _NLP, opt: CollocationOptions, budget: Budget, wall_time_s: float, warm: bool = False) -> _Result:
    import casadi as ca

    ipopt = {
        "tol": opt.tolerance,
        "acceptable_tol": opt.acceptable_tolerance,
        "constr_viol_tol": min(1e-6, opt.tolerance),
        "max_iter": int(budget.max_iterations or opt.max_iterations),
        "max_wall_time": float(max(wall_time_s, 1e-3)),
        "print_level": 5 if budget.verbose else 0,
        "sb": "no" if budget.verbose else "yes",
    }
    if opt.mode == "static":
        # least-squares initial multipliers (Ipopt's default) start the static problem, from a straight
        # line through an obstacle, with multipliers that blow up the Hessian regularisation to 1e15
        # and the MUMPS factorisations with it: zero initial multipliers, measured on shelf at N = 30,
        # 231 -> 131 iterations and 32 s -> 2.7 s, no change elsewhere
        ipopt["constr_mult_init_max"] = 0.0
    if warm:
        # from a planner's path (or an earlier answer) the adaptive barrier update is as good or better:
        # measured with dijkstra (10 deg) warm starts at N = 30 and 50 on the four shipped scenarios,
        # both modes: shelf static 8048 -> 6361 and 320 -> 103 iterations at N = 50, fewer or equal
        # iterations elsewhere, one worse optimum (thesis-lift dynamic N = 30, 3535 -> 3713). From the
        # straight line the monotone default is the more robust (shelf static N = 50 timed out adaptive).
        ipopt["mu_strategy"] = "adaptive"
    ipopt.update(opt.ipopt_options or {})
    solver_opts = {"expand": opt.expand, "print_time": bool(budget.verbose), "record_time": True,
                   "error_on_fail": False, "ipopt": ipopt}
    t0 = time.perf_counter()
    solver = ca.nlpsol("collocation", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g}, solver_opts)
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        sol = solver(x0=nlp.x0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    except RuntimeError as exc:  # e.g. NaN in an evaluation
        return _Result("CasADi_Error", None, None, float("nan"), 0, float("inf"),
                       {"ipopt_status": "CasADi_Error", "ipopt_error": str(exc).splitlines()[-1][:300],
                        "solver_setup_time_s": t_setup, "ipopt_time_s": time.perf_counter() - t0})
    t_solve = time.perf_counter() - t0
    st = solver.stats()
    x = np.asarray(sol["x"], dtype=float).reshape(-1)
    g = np.asarray(sol["g"], dtype=float).reshape(-1)
    viol = max(float(np.max(np.maximum(np.maximum(nlp.lbg - g, g - nlp.ubg), 0.0), initial=0.0)),
               float(np.max(np.maximum(np.maximum(nlp.lbx - x, x - nlp.ubx), 0.0), initial=0.0)))
    status = str(st.get("return_status", "unknown"))
    iters = int(st.get("iter_count", 0))
    t_total = float(st.get("t_wall_total", t_solve))
    evals = {k: float(st.get(f"t_wall_{k}", 0.0)) for k in _EVAL_KEYS}
    out = {
        "ipopt_status": status,
        "iterations": iters,
        "ipopt_time_s": t_total,
        "solver_setup_time_s": t_setup,
        "objective": float(nlp.extra["f_phys"](sol["x"])),
        "constraint_violation": viol,
        "eval_time_s": {k: v for k, v in evals.items()},
        "eval_share": (sum(evals.values()) / t_total) if t_total > 0 else float("nan"),
        "n_eval": {k: int(st.get(f"n_call_{k}", 0)) for k in _EVAL_KEYS},
    }
    slack = [np.max(nlp.block(x, k)) for k in nlp.blocks if k.startswith("slack_")]
    out["elastic_slack_m"] = float(max(slack)) if slack else 0.0
    return _Result(status, x, g, out["objective"], iters, viol, out)


# ====================================================================== unpack and verify


def _finish_static(problem: Problem, opt: CollocationOptions, nlp: _NLP, res: _Result, status: PlanStatus,
                   stats: dict[str, Any]) -> Plan:
    Q = np.clip(nlp.block(res.x, "q").T, problem.q_min, problem.q_max)  # (N+1, n)
    Q[0], Q[-1] = problem.start, problem.goal  # exact ends (bounds are equalities up to Ipopt's relaxation)
    lengths = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    stats["segment_length_rad"] = float(np.mean(lengths))
    stats["spacing_residual_rad"] = float(np.max(lengths) - np.min(lengths))
    # the symbolic static torques are the numpy ones (same RNEA), and the RNEA at rest
    import casadi as ca

    tau_sym = np.asarray(_functions(problem)["static"].map(len(Q))(ca.DM(Q.T))).T
    tau_id = problem.arm.inverse_dynamics(Q, np.zeros_like(Q), np.zeros_like(Q))
    stats["tau_residual_Nm"] = float(max(np.max(np.abs(tau_sym - problem.arm.static_torques(Q))),
                                         np.max(np.abs(tau_id - problem.arm.static_torques(Q)))))
    cost = problem.path_static_cost(Q)
    stats["static_cost"] = cost
    stats["static_cost_exact"] = problem.path_static_cost_exact(Q)
    problems: list[str] = []
    _dense_margins(problem, _densify(Q, problem.motion_resolution_rad), stats)
    valid = problem.path_valid(Q)
    stats["dense_valid"] = bool(valid)
    if not valid:
        problems.append(_first_invalid(problem, Q))
    if stats["tau_residual_Nm"] > 1e-6 * max(1.0, float(np.max(problem.tau_max))):
        problems.append(f"symbolic and numeric static torques differ by {stats['tau_residual_Nm']:.3g} N·m")
    return _package(status, problems, res, Q, cost, None, stats)


def _finish_dynamic(problem: Problem, opt: CollocationOptions, nlp: _NLP, res: _Result, status: PlanStatus,
                    stats: dict[str, Any]) -> Plan:
    times = nlp.extra["times"]
    Q, QD, QDD = (nlp.block(res.x, nm).T for nm in ("q", "qd", "qdd"))  # (K, n)
    Q[0], Q[-1] = problem.start, problem.goal
    QD[0] = QD[-1] = 0.0
    arm = problem.arm
    hs = nlp.extra["hs"]
    tau_cols = arm.inverse_dynamics(Q, QD, QDD)  # the solution's torques at its collocation points
    S = opt.verify_samples
    # the output trajectory: the quintic Hermite interpolant of (q, qd, qdd) at the knots, so that
    # qd = dq/dt and qdd = dqd/dt exactly (C2); the collocated torques are interpolated as the scheme
    # assumes (quadratic through knot-midpoint-knot for Hermite-Simpson, linear for trapezoidal)
    t, q, qd, qdd = _dense_quintic(times[::2] if hs else times, *(_knots(x.T, hs).T for x in (Q, QD, QDD)), S)
    tau_sol = _dense_torque(tau_cols, hs, S)
    problems: list[str] = []
    # the quintic may leave a joint bound it touches by a hair between the check points: clip, and say
    # so when it is more than a hair
    q_in = np.clip(q, problem.q_min, problem.q_max)
    clip = float(np.max(np.abs(q_in - q)))
    stats["bound_clip_rad"] = clip
    if clip > 1e-3:
        problems.append(f"the interpolated trajectory leaves the joint bounds by {np.rad2deg(clip):.3g} deg")
    q = q_in
    tau = arm.inverse_dynamics(q, qd, qdd)
    resid = float(np.max(np.abs(tau - tau_sol)))
    tmax = float(np.max(problem.tau_max))
    stats["tau_residual_Nm"] = resid
    stats["tau_residual_rel"] = resid / tmax
    W = problem.torque_weight
    rate = np.sum((W * tau) ** 2, axis=1)
    cost = float(np.trapezoid(rate, t))
    stats["dynamic_cost_dense"] = cost
    stats["dynamic_cost_nlp"] = res.f
    excess_tau = float(np.max(np.abs(tau) / problem.tau_max)) - 1.0
    stats["dense_torque_excess"] = excess_tau
    if resid > opt.verify_tolerance * tmax:
        problems.append(f"dense inverse dynamics differ from the collocated torques by {resid:.3g} N·m "
                        f"(> {opt.verify_tolerance:g} x {tmax:g} N·m): increase N")
    if excess_tau > opt.verify_tolerance:
        j = int(np.argmax(np.max(np.abs(tau) / problem.tau_max, axis=0)))
        problems.append(f"between the knots joint {j + 1}'s torque exceeds its limit by {100 * excess_tau:.2f} %")
    if problem.qd_max is not None:
        excess_v = float(np.max(np.abs(qd) / problem.qd_max)) - 1.0
        stats["dense_speed_excess"] = excess_v
        if excess_v > opt.verify_tolerance:
            problems.append(f"between the knots a joint speed exceeds its limit by {100 * excess_v:.2f} %")
    # the evaluator's test of a trajectory: problem.path_valid on its samples (chords included)
    _dense_margins(problem, q, stats)
    valid = problem.path_valid(q)
    stats["dense_valid"] = bool(valid)
    if not valid:
        problems.append(_first_invalid(problem, q, t))
    traj = Trajectory(times=t, q=q, qd=qd, qdd=qdd, tau=tau)
    knots = Q[:: 2] if nlp.extra["hs"] else Q
    return _package(status, problems, res, knots, cost, traj, stats)


_SLACK_TOL_M = 1e-6


def _dense_margins(problem: Problem, q: np.ndarray, stats: dict[str, Any]) -> None:
    """Smallest clearance (m) and largest static-torque excess (max |tau_g| / tau_max - 1) over dense q."""
    stats["dense_min_clearance_m"] = float(np.min(problem.clearance(q))) if problem.obstacles else float("inf")
    stats["dense_static_torque_excess"] = float(np.max(np.abs(problem.arm.static_torques(q)) / problem.tau_max)) - 1


def _densify(w: np.ndarray, step: float) -> np.ndarray:
    """The polyline through (k, n) points cut into pieces of at most ``step`` (inf-norm, rad)."""
    parts = [w[:1]]
    for a, b in itertools.pairwise(w):
        p = max(int(np.ceil(np.max(np.abs(b - a)) / step)), 1)
        parts.append(a + (np.arange(1, p + 1)[:, None] / p) * (b - a))
    return np.concatenate(parts)


def _package(status: PlanStatus, problems: list[str], res: _Result, waypoints: np.ndarray, cost: float,
             traj: Trajectory | None, stats: dict[str, Any]) -> Plan:
    slack = float(res.stats.get("elastic_slack_m", 0.0))
    if slack > _SLACK_TOL_M:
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


def _first_invalid(problem: Problem, Q: np.ndarray, times: np.ndarray | None = None) -> str:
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


def _dense_quintic(tk: np.ndarray, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray,
                   S: int) -> tuple[np.ndarray, ...]:
    """Samples of the quintic Hermite through knots at times tk (m,) with values (m, n): S per interval.

    Returns t (N S + 1,), q, qd, qdd (N S + 1, n).
    """
    h = tk[1] - tk[0]
    fr = np.arange(S) / S
    parts = [[np.stack([_quintic_at(Q.T, QD.T, QDD.T, f, h, d).T for f in fr], axis=1).reshape(-1, Q.shape[1])]
             for d in range(3)]
    t = (tk[:-1, None] + fr[None, :] * h).reshape(-1)
    q, qd, qdd = (np.vstack([p[0], last[-1:]]) for p, last in zip(parts, (Q, QD, QDD), strict=True))
    return np.append(t, tk[-1]), q, qd, qdd


def _dense_torque(tau_cols: np.ndarray, hs: bool, S: int) -> np.ndarray:
    """The collocated torques (K, n) interpolated as the scheme assumes, S samples per interval."""
    fr = (np.arange(S) / S)[None, :, None]
    if hs:
        t0, tc, t1 = tau_cols[0:-2:2, None], tau_cols[1:-1:2, None], tau_cols[2::2, None]
        v = 2 * (fr - 0.5) * (fr - 1) * t0 - 4 * fr * (fr - 1) * tc + 2 * fr * (fr - 0.5) * t1
    else:
        v = tau_cols[:-1, None] + fr * (tau_cols[1:, None] - tau_cols[:-1, None])
    return np.vstack([v.reshape(-1, tau_cols.shape[1]), tau_cols[-1:]])


# ====================================================================== initial guesses


def _arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative joint-space arc length at each waypoint, rad; (k, n) -> (k,)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _resample(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points of the polyline at arc lengths s (rad); (m,) -> (m, n)."""
    path = np.asarray(path, dtype=float)
    sl = _arc_length(path)
    if sl[-1] <= 0:
        return np.repeat(path[:1], len(s), axis=0)
    return np.stack([np.interp(s, sl, path[:, j]) for j in range(path.shape[1])], axis=1)


def _quintic(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk rest-to-rest law s(u) = 10u^3 - 15u^4 + 6u^5 and its first two derivatives in u."""
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4, 60 * u - 180 * u**2 + 120 * u**3)


def _timed_guess(path: np.ndarray, T: float, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """Time a polyline by the quintic minimum-jerk law in arc length: q, qd, qdd at ``times``, each (n, K).

    s(t) = L (10 r^3 - 15 r^4 + 6 r^5), r = t / T, along the polyline itself (the law of
    :func:`dynamics.timing.minimum_jerk_samples`, here without its spline through the waypoints);
    the velocity follows the current segment and the corners' impulses are left out: a guess, not a
    feasible trajectory. Measured against that spline through dijkstra's lattice waypoints (which
    overshoots between them): the same or lower optimum on every shipped scenario, and on
    thesis-lift at N = 50, 33 instead of 57 iterations (exact instead of acceptable).
    """
    path = np.asarray(path, dtype=float)
    sl = _arc_length(path)
    L = sl[-1]
    if L <= 0:
        q = np.repeat(path[:1], len(times), axis=0)
        z = np.zeros_like(q)
        return q.T, z.T, z.T
    s, ds, dds = _quintic(np.clip(times / T, 0.0, 1.0))
    q = _resample(path, s * L)
    seg = np.clip(np.searchsorted(sl, s * L, side="right") - 1, 0, len(path) - 2)
    d = np.diff(path, axis=0)
    dn = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-18)
    u = dn[seg]
    qd = u * (L * ds / T)[:, None]
    qdd = u * (L * dds / T**2)[:, None]
    return q.T, qd.T, qdd.T


# ====================================================================== timings


def collocation_timings(
    problem: Problem,
    Ns: tuple[int, ...] = (25, 50, 100),
    mode: str = "dynamic",
    scheme: str = "hermite_simpson",
    warm_start: str | None = "dijkstra",
    warm_start_options: dict[str, Any] | None = None,
    time_limit_s: float = 60.0,
    expand_variants: tuple[bool, ...] = (True, False),
    warm_expand: bool = True,
) -> list[dict[str, Any]]:
    """Where collocation spends its time, for ``liftbench perf collocation``.

    For every N: a cold start (straight line) with each ``expand`` setting, and a warm start from
    ``warm_start`` (with ``expand=warm_expand``) when that planner is available.

    Returns:
        one dict per run: N, start ("cold"/"warm"), expand, status, ipopt_status, iterations,
        build_time_s (NLP graph), solver_setup_time_s (nlpsol, incl. the SX expansion),
        ipopt_time_s, per-iteration ms, eval_share (share of Ipopt's wall time spent in CasADi's
        function and derivative evaluations), eval times per kind (f, g, grad_f, jac_g, hess_l),
        warm_start_time_s, cost (the planner's cost) and tau_residual_Nm.
    """
    from planners.base import UnknownPlannerError

    rows: list[dict[str, Any]] = []
    runs: list[tuple[str, bool]] = [("cold", e) for e in expand_variants]
    if warm_start is not None:
        try:
            get_planner(warm_start, **(warm_start_options or {}))
            runs.append(("warm", warm_expand))
        except UnknownPlannerError:
            pass
    for N in Ns:
        for start, expand in runs:
            opts: dict[str, Any] = {"mode": mode, "N": int(N), "scheme": scheme, "expand": expand}
            if start == "warm":
                opts.update(warm_start=warm_start, warm_start_options=dict(warm_start_options or {}))
            plan = get_planner("collocation", **opts).plan(problem, Budget(time_limit_s=time_limit_s))
            st = plan.stats
            ev = st.get("eval_time_s", {})
            iters = int(st.get("iterations", 0))
            rows.append({
                "N": int(N), "mode": mode, "scheme": scheme, "start": start, "expand": expand,
                "status": plan.status.value, "ipopt_status": st.get("ipopt_status"), "iterations": iters,
                "n_variables": st.get("n_variables"), "n_constraints": st.get("n_constraints"),
                "build_time_s": st.get("build_time_s", math.nan),
                "solver_setup_time_s": st.get("solver_setup_time_s", math.nan),
                "ipopt_time_s": st.get("ipopt_time_s", math.nan),
                "ms_per_iteration": 1e3 * st.get("ipopt_time_s", math.nan) / max(iters, 1),
                "eval_share": st.get("eval_share", math.nan),
                **{f"t_{k}_s": ev.get(k, math.nan) for k in _EVAL_KEYS},
                "warm_start_time_s": st.get("warm_start_time_s", 0.0),
                "total_time_s": st.get("solve_time_s", math.nan),
                "cost": plan.cost, "tau_residual_Nm": st.get("tau_residual_Nm", math.nan),
            })
    return rows


__all__ = ["CollocationOptions", "CollocationPlanner", "collocation_timings"]

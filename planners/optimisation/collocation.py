"""Direct collocation with CasADi + Ipopt: a locally optimal path (static mode) or trajectory (dynamic mode).

Two problems, one planner (``collocation``):

``mode = "dynamic"``: minimise J = integral_0^T ||W tau(t)||^2 dt, (N·m)^2·s, over a fixed
duration T = ``problem.duration_s``, rest to rest (qd = 0 at both ends; qdd free), with W =
diag(``problem.torque_weight``) as in the static objective (so J at rest is the static rate
times T; the evaluator's ``dynamic_cost_N2m2s`` is unweighted, the same when W = 1), under every
limit of the problem: joint bounds, |tau| <= tau_max, |qd| <= qd_max and |qdd| <= qdd_max when
given, static torque limits, no link touching an obstacle.

``mode = "static"``: the continuous counterpart of the lattice search. N+1 points from start to
goal, equally spaced in joint space, minimising the trapezoid sum sum_k ||q_k+1 - q_k|| (c_k +
c_k+1) / 2 of the static rate c(q) = ||W tau_g(q)||^2 + length_weight under the same validity
constraints. Equal spacing stops the optimiser exploiting the quadrature (bunching points where c
is low and jumping over costly regions); ``plan.cost`` is ``problem.path_static_cost`` of the answer.

The parts, where a reader would look for them:

- :mod:`~planners.optimisation.options`: the options;
- :mod:`~planners.optimisation.guesses`: initial paths (straight line, folds) and their timing;
- :mod:`~planners.optimisation.transcription` (+ :mod:`~planners.optimisation.separation` for the
  obstacles): the NLP, built once per shape with every number a parameter or a bound;
- :mod:`~planners.optimisation.hermite`: the quintic Hermite interpolant (output trajectory, checks);
- :mod:`~planners.optimisation.solver`: one Ipopt solver per shape and process, budgets;
- :mod:`~planners.optimisation.verification`: the output trajectory, the dense check of every
  limit (within ``verify_tolerance`` = 1e-4), the status, the back-off of a broken limit;
- :mod:`~planners.optimisation.timings`: where the time goes, for ``liftbench perf collocation``;
- this module: the planner (starts, refinements, multistart).

Status: Ipopt's return maps to the plan status (Solve_Succeeded -> exact, Solved_To_Acceptable_Level
-> approximate, the budget's deadline or iteration cap -> timeout, anything else -> failed, with
the most violated constraint of the last iterate in the message). ``exact`` survives only when the
dense check keeps every limit within 1e-4 relative and ``problem.path_valid`` holds: when a limit
is broken between the collocation points, that limit is backed off there by the measured overshoot
and the NLP re-solved from the answer (``max_refinements`` times); still broken, the answer is
``approximate`` with the reason. A local method started from a straight line through an obstacle
can converge to local infeasibility: start it from a global planner's path (``warm_start``), or
several starts (``multistart``), since the problems have several local optima. Measured (N = 50,
``multistart = true``): thesis-lift static from the straight line 10832, from the lattice path 5323,
from a wrist fold 6158; heavy-lift static 18557 / 17348 / 18371; thesis-lift dynamic without its
acceleration limit has two optima 4.9 % apart (3353.6 and 3508, the wrist folded either way), with
it the six starts end within 0.02 % (4096.5-4097.7).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from planners.base import Budget, Plan, Planner, PlanStatus, available_planners, get_planner, register_planner
from planners.optimisation.guesses import fold_names, fold_path
from planners.optimisation.options import CollocationOptions
from planners.optimisation.solver import get_solver, plan_status, solve
from planners.optimisation.timings import collocation_timings
from planners.optimisation.transcription import Backoff, call_data, initial_point, objective_scale
from planners.optimisation.verification import FINISH_KEYS, SLACK_TOL_M, finish_dynamic, finish_static, tightened

if TYPE_CHECKING:
    from planners.problem import Problem

#: planner runs by start name (multistart); options default per start
_START_PLANNERS = {"lattice": ("dijkstra", {"resolution_deg": 10}), "fast_marching": ("fast_marching", {})}


class _Counter:
    """Ipopt iterations left in this call (None: no cap) and the running totals."""

    def __init__(self, cap: int | None) -> None:
        self.cap, self.used = cap, 0

    @property
    def left(self) -> int | None:
        return None if self.cap is None else max(self.cap - self.used, 0)


def _too_short(problem: Problem, opt: CollocationOptions) -> str:
    """Why no rest-to-rest motion of duration T exists, when a joint alone proves it; else "".

    A joint moving D rad from rest to rest with |qd| <= V and |qdd| <= A needs at least
    2 sqrt(D / A) (D <= V^2 / A: it never reaches V) or D / V + V / A (accelerate, cruise, brake).
    """
    T = float(problem.duration_s)
    for j, D in enumerate(np.abs(problem.goal - problem.start)):
        V = np.inf if problem.qd_max is None else float(problem.qd_max[j])
        A = np.inf if (problem.qdd_max is None or not opt.acceleration_limits) else float(problem.qdd_max[j])
        if not np.isfinite(V) and not np.isfinite(A):
            continue
        t = (D / V if not np.isfinite(A) else 2 * np.sqrt(D / A) if D <= V * V / A else D / V + V / A)
        if t > T * (1 + 1e-9):
            return (f"infeasible at T = {T:g} s: joint {j + 1} must move {np.rad2deg(D):.4g} deg from rest to rest, "
                    f"which takes at least {t:.4g} s under its speed limit {V:g} rad/s and acceleration limit "
                    f"{A:g} rad/s^2")
    return ""


@register_planner
class CollocationPlanner(Planner):
    """CasADi/Ipopt direct collocation: static path optimisation or min integral tau^2 dt at fixed T.

    ``produces_trajectory`` is set per instance: True in dynamic mode (``plan.trajectory`` is the
    densely sampled optimal trajectory, which the evaluator scores as it is), False in static mode
    (the waypoints are timed by the common fixed-T law like any other path).
    ``supports_max_iterations``: ``Budget.max_iterations`` caps the Ipopt iterations of the call.
    """

    name = "collocation"
    Options = CollocationOptions
    supports_max_iterations: ClassVar[bool] = True

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self.produces_trajectory = self.options.mode == "dynamic"

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        t_start = time.perf_counter()
        deadline = budget.deadline(t_start)
        opt: CollocationOptions = self.options  # type: ignore[assignment]
        stats: dict[str, Any] = {"mode": opt.mode, "scheme": opt.scheme if opt.mode == "dynamic" else "trapezoid",
                                 "N": opt.N, "expand": opt.expand, "warm_start": opt.warm_start}
        if opt.mode == "static" and np.allclose(problem.start, problem.goal, atol=1e-12, rtol=0):
            wp = np.stack([problem.start, problem.goal])
            stats.update(ipopt_status="not_run", iterations=0)
            return Plan(PlanStatus.EXACT, waypoints=wp, cost=problem.path_static_cost(wp), stats=stats,
                        message="start equals goal")
        if opt.mode == "dynamic":
            why = _too_short(problem, opt)
            if why:
                stats.update(ipopt_status="not_run", iterations=0)
                return Plan(PlanStatus.FAILED, stats=stats, message=why)
        counter = _Counter(budget.max_iterations)
        names = opt.start_names()
        if not names:
            notes: list[str] = []
            path, kind = self._single_start(problem, opt, budget, stats, notes)
            stats["initial_guess"] = kind
            plan = self._solve_from(problem, opt, path, kind == "warm_start", budget, deadline, counter, stats)
            if notes:
                plan.message = "; ".join([m for m in (plan.message, *notes) if m])
            plan.stats["solve_time_s"] = time.perf_counter() - t_start
            return plan
        return self._multistart(problem, opt, names, budget, deadline, counter, stats, t_start)

    # ------------------------------------------------------------------ starts

    def _start_path(self, problem: Problem, opt: CollocationOptions, name: str, budget: Budget,
                    deadline: float, stats: dict[str, Any]) -> np.ndarray | str:
        """The initial path of a start, or why there is none."""
        if name == "straight_line":
            return np.stack([problem.start, problem.goal])
        if name.startswith("fold_j"):
            return fold_path(problem, name, opt.multistart_fold_rad)
        if name == "warm_start":
            planner, options = opt.warm_start, opt.warm_start_options
        else:
            planner, default = _START_PLANNERS[name]
            options = {**default, **opt.multistart_options.get(name, {})}
            if planner not in available_planners():
                return f"planner {planner!r} is not registered"
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            return "no time left"
        wb = Budget(time_limit_s=min(budget.time_limit_s * opt.warm_start_fraction, remaining), seed=budget.seed,
                    verbose=budget.verbose)
        t0 = time.perf_counter()
        wplan = get_planner(planner, **options).plan(problem, wb)
        stats[f"start_{name}_time_s"] = time.perf_counter() - t0
        if wplan.solved and wplan.waypoints is not None and len(wplan.waypoints) >= 2:
            return np.asarray(wplan.waypoints, dtype=float)
        return f"{planner} gave {wplan.status.value}" + (f": {wplan.message}" if wplan.message else "")

    def _single_start(self, problem: Problem, opt: CollocationOptions, budget: Budget, stats: dict[str, Any],
                      notes: list[str]) -> tuple[np.ndarray, str]:
        """The straight line, or the warm-start planner's path."""
        path = np.stack([problem.start, problem.goal])
        if opt.initial_path is not None:
            ip = np.asarray(opt.initial_path, dtype=float)
            if ip.shape[1] != problem.n:
                raise ValueError(f"initial_path has {ip.shape[1]} joints, the problem {problem.n}")
            stats["warm_start_static_cost"] = problem.path_static_cost(ip)
            return ip, "warm_start"
        if opt.warm_start is None:
            return path, "straight_line"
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
            return path, "warm_start"
        notes.append(f"warm start {opt.warm_start!r} gave {wplan.status.value}"
                     f"{': ' + wplan.message if wplan.message else ''}; started from the straight line")
        return path, "straight_line"

    def _multistart(self, problem: Problem, opt: CollocationOptions, names: list[str], budget: Budget,
                    deadline: float, counter: _Counter, stats: dict[str, Any], t_start: float) -> Plan:
        expanded: list[str] = []
        for nm in names:
            for s in (fold_names(problem.n) if nm == "folds" else [nm]):
                if s not in expanded:
                    expanded.append(s)
        plans: dict[str, Plan] = {}
        skipped: dict[str, str] = {}
        totals = {"iterations": 0, "ipopt_time_s": 0.0, "build_time_s": 0.0, "solver_setup_time_s": 0.0}
        for name in expanded:
            if time.perf_counter() >= deadline or counter.left == 0:
                skipped[name] = "the budget was spent"
                continue
            path = self._start_path(problem, opt, name, budget, deadline, stats)
            if isinstance(path, str):
                skipped[name] = path
                continue
            pl = self._solve_from(problem, opt, path, name not in ("straight_line",) and not name.startswith("fold"),
                                  budget, deadline, counter, {})
            plans[name] = pl
            for k in totals:
                totals[k] += pl.stats.get(k, 0)
        rank = {PlanStatus.EXACT: 0, PlanStatus.APPROXIMATE: 1}
        if not plans:
            return Plan(PlanStatus.TIMEOUT if time.perf_counter() >= deadline else PlanStatus.FAILED, stats=stats,
                        message="multistart: no start ran (" + "; ".join(f"{k}: {v}" for k, v in skipped.items())
                        + ")")
        best = min(plans, key=lambda k: (rank.get(plans[k].status, 2) if plans[k].solved else 3,
                                         plans[k].cost if math.isfinite(plans[k].cost) else math.inf))
        plan = plans[best]
        costs = {k: (float(p.cost) if p.solved else float("nan")) for k, p in plans.items()}
        solved = [c for c in costs.values() if math.isfinite(c)]
        stats.update({k: v for k, v in plan.stats.items()})
        stats.update(totals)
        stats.update({
            "initial_guess": f"multistart:{best}",
            "multistart_costs": costs,
            "multistart_status": {k: p.status.value for k, p in plans.items()},
            "multistart_best": best,
            "multistart_spread": (max(solved) - min(solved)) / min(solved) if solved and min(solved) > 0
            else float("nan"),
            "multistart_skipped": skipped,
        })
        plan.stats = stats
        note = f"multistart: best of {len(plans)} starts is {best!r}"
        if skipped:
            note += " (skipped: " + "; ".join(f"{k}: {v}" for k, v in skipped.items()) + ")"
        if plan.status is not PlanStatus.EXACT:
            plan.message = "; ".join(m for m in (plan.message, note) if m)
        stats["solve_time_s"] = time.perf_counter() - t_start
        return plan

    # ------------------------------------------------------------------ one start

    def _solve_from(self, problem: Problem, opt: CollocationOptions, path: np.ndarray, warm: bool, budget: Budget,
                    deadline: float, counter: _Counter, stats: dict[str, Any]) -> Plan:
        """Build (or reuse), solve and verify from one initial path; back off broken limits and re-solve."""
        attempts: list[dict[str, Any]] = []
        stats["attempts"] = attempts
        for k in ("iterations", "ipopt_time_s", "build_time_s", "solver_setup_time_s"):
            stats[k] = 0
        stats["nlp_cached"] = True
        backoff = Backoff.none(problem.n)
        run_opt = opt
        x_prev: np.ndarray | None = None
        guess = None
        layout_prev = None
        plan: Plan | None = None
        for attempt in range(opt.max_refinements + 1):
            # refinements re-solve with the same solver (same Ipopt options): one solver per shape
            entry, cached = get_solver(problem, run_opt, warm, budget.verbose)
            layout = entry.layout
            if not cached:
                stats["build_time_s"] += entry.build_time_s
                stats["solver_setup_time_s"] += entry.setup_time_s
                stats["nlp_cached"] = False
            d = call_data(layout, problem, run_opt, backoff)
            lbx, ubx, lbg, ubg = layout.bounds(d)
            x0, values = initial_point(layout, d, path, guess, lbx, ubx)
            if x_prev is not None and layout is layout_prev:
                x0 = np.clip(x_prev, lbx, ubx)
            values["f_ref"] = objective_scale(layout, x0, values, d)
            p = layout.pvec(values)
            stats["n_variables"], stats["n_constraints"] = layout.nx, layout.ng
            if time.perf_counter() >= deadline:
                if plan is not None:  # keep the last verified-or-not answer
                    break
                return Plan(PlanStatus.TIMEOUT, stats=stats,
                            message="the time budget was spent before Ipopt started (start planner and NLP build)")
            res = solve(entry, x0, p, lbx, ubx, lbg, ubg, deadline, counter.left)
            counter.used += res.iterations
            for k in ("iterations", "ipopt_time_s"):
                stats[k] += res.stats.get(k, 0)
            stats.update({k: v for k, v in res.stats.items() if k not in ("iterations", "ipopt_time_s")})
            attempts.append({"ipopt_status": res.return_status, "iterations": res.iterations,
                             "ipopt_time_s": res.stats.get("ipopt_time_s", 0.0), "nlp_cached": cached,
                             "clearance_margin_m": run_opt.clearance_margin_m, "segment_checks": run_opt.segment_checks,
                             "backoff_torque": backoff.tau.tolist(), "backoff_speed": backoff.qd.tolist(),
                             "backoff_acceleration": backoff.qdd.tolist()})
            status = plan_status(res, budget)
            if not status.solved:
                if plan is not None:  # a refinement failed: keep the previous answer, say so
                    plan.message = "; ".join(m for m in (plan.message, f"refinement {attempt} ended with "
                                                         f"{res.return_status}") if m)
                    break
                return self._failure(problem, opt, layout, d, res, status, stats, path, lbx, ubx, lbg, ubg)
            finish = finish_static if opt.mode == "static" else finish_dynamic
            plan = finish(problem, run_opt, layout, d, res, status, dict(stats))
            if plan.stats.get("verified") or attempt == opt.max_refinements:
                break
            nxt = tightened(run_opt, backoff, plan.stats)
            if nxt is None:
                break
            if opt.mode == "static":
                path = layout.block(res.x, "q").T
            else:
                guess = tuple(layout.block(res.x, nm) for nm in ("q", "qd", "qdd"))
            x_prev, layout_prev = res.x, layout
            run_opt, backoff = nxt
        assert plan is not None
        if float(plan.stats.get("elastic_slack_m", 0.0)) > SLACK_TOL_M:
            # the local optimum goes through an obstacle: not a path at all
            plan = Plan(PlanStatus.FAILED, stats=plan.stats, message="Ipopt found no collision-free optimum: "
                        + layout.diagnose_slack(res.x) + "; " + plan.message)
        stats.update({k: v for k, v in plan.stats.items() if k not in stats or k in FINISH_KEYS})
        stats["refinements"] = len(attempts) - 1
        plan.stats = stats
        return plan

    @staticmethod
    def _failure(problem: Problem, opt: CollocationOptions, layout: Any, d: Any, res: Any, status: PlanStatus,
                 stats: dict[str, Any], path: np.ndarray, *bounds: np.ndarray) -> Plan:
        reason = layout.diagnose(d, res.x, res.g, *bounds)
        if res.stopped_by:
            what = f"spent the {res.stopped_by}"
        else:
            what = "ran out of time" if status is PlanStatus.TIMEOUT else "found no feasible optimum"
        msg = f"Ipopt {what} ({res.return_status}, {res.iterations} iterations)"
        if reason:
            msg += f"; at the last iterate: {reason}"
        if status is PlanStatus.FAILED and opt.warm_start is None and len(path) == 2 and not problem.path_valid(path):
            msg += ("; the straight-line initial guess is itself invalid, and a local method may not "
                    "find its way out: try a global planner's path as the start (warm_start='dijkstra')")
        return Plan(status, stats=stats, message=msg)


__all__ = ["CollocationOptions", "CollocationPlanner", "collocation_timings"]

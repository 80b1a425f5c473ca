"""Ipopt on the collocation NLP: one solver per NLP shape and process, re-solved with new numbers.

The graph of :mod:`planners.optimisation.transcription` holds no number of any problem, so the
``casadi.nlpsol`` built for a :class:`ShapeKey` (and a set of Ipopt options) is kept in a
per-process cache and called again with the next problem's parameters, bounds and initial point:
a long-lived worker of the runner, a multistart, or a refinement pays the graph, the derivative
construction and (with ``expand``) the SX expansion once. Nothing of a call survives in the solver
but its structure: every input (x0, p, lbx, ubx, lbg, ubg) is given anew, and the tests check that
a cached solver gives the same answer as a fresh one.

Budgets. Ipopt's options are fixed when the solver is built, so the call's deadline and the
budget's iteration cap are enforced by an ``iteration_callback`` that stops Ipopt (status
``User_Requested_Stop``) once the deadline has passed or the call's remaining iterations are
spent; Ipopt's own ``max_iter`` is the planner option ``max_iterations``. The iteration cap counts
Ipopt iterations, so a run with it gives the same iterates on any machine.
"""

from __future__ import annotations

import json
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.base import Budget, PlanStatus
from planners.optimisation.transcription import Layout, ShapeKey, build_layout

if TYPE_CHECKING:
    from planners.optimisation.options import CollocationOptions
    from planners.problem import Problem

# Ipopt return status -> plan status; anything not listed is a failure.
IPOPT_STATUS = {
    "Solve_Succeeded": PlanStatus.EXACT,
    "Solved_To_Acceptable_Level": PlanStatus.APPROXIMATE,
    "Feasible_Point_Found": PlanStatus.APPROXIMATE,
    "Maximum_WallTime_Exceeded": PlanStatus.TIMEOUT,
    "Maximum_CpuTime_Exceeded": PlanStatus.TIMEOUT,
}
EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
#: solvers kept per process (least recently used dropped first). One costs memory: measured on
#: thesis-lift, dynamic mode with expand, ~47 MB at N = 50 and ~88 MB at N = 100 (process RSS growth)
CACHE_SIZE = 8


@dataclass
class Result:
    """One Ipopt run: its status, iterate, constraint values, physical objective and figures."""

    return_status: str
    x: np.ndarray | None
    g: np.ndarray | None
    f: float
    iterations: int
    violation: float
    stats: dict[str, Any]
    stopped_by: str = ""  # "time budget" / "iteration budget" when the callback stopped Ipopt


def _stopper_class() -> type:
    import casadi as ca

    class Stopper(ca.Callback):
        """Ipopt's iteration callback: stop at the deadline or when the iterations are spent."""

        def __init__(self, nx: int, ng: int, np_: int) -> None:
            ca.Callback.__init__(self)
            self.dims = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
            self.arm(float("inf"), None)
            self.construct("collocation_stop", {})

        def arm(self, deadline: float, iterations: int | None) -> None:
            self.deadline, self.iterations, self.calls, self.reason = deadline, iterations, 0, ""

        def get_n_in(self) -> int:
            return ca.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return ca.nlpsol_out(i)

        def get_name_out(self, i: int) -> str:
            return "ret"

        def get_sparsity_in(self, i: int) -> Any:
            n = self.dims.get(ca.nlpsol_out(i))
            return ca.Sparsity(0, 0) if n is None else ca.Sparsity.dense(n, 1)

        def eval(self, arg: Any) -> list[int]:
            self.calls += 1  # the first call is at iteration 0
            if self.iterations is not None and self.calls - 1 >= self.iterations:
                self.reason = "iteration budget"
            elif time.perf_counter() > self.deadline:
                self.reason = "time budget"
            return [1 if self.reason else 0]

    return Stopper


@dataclass
class CachedSolver:
    """A built Ipopt solver for one shape and its figures."""

    layout: Layout
    solver: Any
    stopper: Any
    build_time_s: float
    setup_time_s: float
    calls: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


_CACHE: OrderedDict[tuple, CachedSolver] = OrderedDict()


def clear_cache() -> None:
    """Forget every built solver (the next call builds afresh)."""
    _CACHE.clear()


def cache_size() -> int:
    return len(_CACHE)


def ipopt_options(opt: CollocationOptions, warm: bool, verbose: bool) -> dict[str, Any]:
    """The Ipopt options of a solve (fixed at the solver's construction)."""
    ipopt: dict[str, Any] = {
        "tol": opt.tolerance,
        "acceptable_tol": opt.acceptable_tolerance,
        "constr_viol_tol": min(1e-6, opt.tolerance),
        "max_iter": int(opt.max_iterations),
        "print_level": 5 if verbose else 0,
        "sb": "no" if verbose else "yes",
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
    # MUMPS's own scaling (mumps_permuting_scaling = mumps_scaling = 0) was tried off: thesis-lift dynamic
    # N = 50 27 % faster, but shelf 1.2-1.9x slower and other iterates on 2 of 16 scenario x mode x N cases
    ipopt.update(opt.ipopt_options or {})
    return ipopt


def get_solver(problem: Problem, opt: CollocationOptions, warm: bool, verbose: bool) -> tuple[CachedSolver, bool]:
    """The solver of this problem's shape and these options: (solver, True if it came from the cache)."""
    import casadi as ca

    key = ShapeKey.of(problem, opt)
    ipopt = ipopt_options(opt, warm, verbose)
    ckey = (key, bool(opt.expand), json.dumps(ipopt, sort_keys=True, default=str), bool(verbose))
    hit = _CACHE.get(ckey)
    if hit is not None:
        _CACHE.move_to_end(ckey)
        return hit, True
    t0 = time.perf_counter()
    layout = build_layout(key)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    stopper = _stopper_class()(layout.nx, layout.ng, int(layout.p.numel()))
    solver_opts = {"expand": bool(opt.expand), "print_time": bool(verbose), "record_time": True,
                   "error_on_fail": False, "iteration_callback": stopper, "ipopt": ipopt}
    solver = ca.nlpsol("collocation", "ipopt", {"x": layout.x, "p": layout.p, "f": layout.f, "g": layout.g},
                       solver_opts)
    entry = CachedSolver(layout, solver, stopper, t_build, time.perf_counter() - t0)
    _CACHE[ckey] = entry
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return entry, False


def solve(entry: CachedSolver, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray,
          ubg: np.ndarray, deadline: float, iterations_left: int | None) -> Result:
    """One Ipopt run of a cached solver with this call's numbers."""
    entry.calls += 1
    entry.stopper.arm(deadline, iterations_left)
    solver, layout = entry.solver, entry.layout
    t0 = time.perf_counter()
    try:
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError as exc:  # e.g. NaN in an evaluation
        return Result("CasADi_Error", None, None, float("nan"), 0, float("inf"),
                      {"ipopt_status": "CasADi_Error", "ipopt_error": str(exc).splitlines()[-1][:300],
                       "ipopt_time_s": time.perf_counter() - t0})
    t_solve = time.perf_counter() - t0
    st = solver.stats()
    x = np.asarray(sol["x"], dtype=float).reshape(-1)
    g = np.asarray(sol["g"], dtype=float).reshape(-1)
    viol = max(float(np.max(np.maximum(np.maximum(lbg - g, g - ubg), 0.0), initial=0.0)),
               float(np.max(np.maximum(np.maximum(lbx - x, x - ubx), 0.0), initial=0.0)))
    status = str(st.get("return_status", "unknown"))
    iters = int(st.get("iter_count", 0))
    t_total = float(st.get("t_wall_total", t_solve))
    evals = {k: float(st.get(f"t_wall_{k}", 0.0)) for k in EVAL_KEYS}
    out = {
        "ipopt_status": status,
        "iterations": iters,
        "ipopt_time_s": t_total,
        "objective": float(layout.f_phys(sol["x"], p)),
        "constraint_violation": viol,
        "eval_time_s": evals,
        "eval_share": (sum(evals.values()) / t_total) if t_total > 0 else float("nan"),
        "n_eval": {k: int(st.get(f"n_call_{k}", 0)) for k in EVAL_KEYS},
        "elastic_slack_m": layout.elastic_slack(x),
    }
    stopped = entry.stopper.reason if status == "User_Requested_Stop" else ""
    if stopped:
        out["stopped_by"] = stopped
    return Result(status, x, g, out["objective"], iters, viol, out, stopped)


def plan_status(res: Result, budget: Budget) -> PlanStatus:
    """The plan status an Ipopt run maps to (before the verification)."""
    if res.stopped_by:
        return PlanStatus.TIMEOUT
    status = IPOPT_STATUS.get(res.return_status, PlanStatus.FAILED)
    if res.return_status == "Search_Direction_Becomes_Too_Small" and res.violation <= 1e-6:
        status = PlanStatus.APPROXIMATE
    return status


__all__ = ["EVAL_KEYS", "IPOPT_STATUS", "CachedSolver", "Result", "cache_size", "clear_cache", "get_solver",
           "ipopt_options", "plan_status", "solve"]

"""Where collocation spends its time, for ``liftbench perf collocation``: first and repeated calls."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

from planners.base import Budget, UnknownPlannerError, get_planner
from planners.optimisation.solver import EVAL_KEYS, clear_cache

if TYPE_CHECKING:
    from planners.problem import Problem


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
    calls: int = 2,
) -> list[dict[str, Any]]:
    """Where collocation spends its time.

    For every N and ``expand`` setting: ``calls`` cold starts (straight line) in a row, the first
    on an empty NLP cache (``call`` 1: graph, derivatives and expansion built), the next ones on the
    cached solver (what a long-lived worker pays from its second problem on); then a warm start from
    ``warm_start`` (with ``expand=warm_expand``, cached NLP) when that planner is available.

    Returns:
        one dict per run: N, start ("cold"/"warm"), call (1, 2, ...), expand, nlp_cached, status,
        ipopt_status, iterations, build_time_s (NLP graph), solver_setup_time_s (nlpsol, incl. the SX
        expansion; 0 when cached), ipopt_time_s, per-iteration ms, eval_share (share of Ipopt's wall
        time spent in CasADi's function and derivative evaluations), eval times per kind,
        warm_start_time_s, total_time_s (the planner call, wall), cpu_time_s (its process CPU time: the
        figure to read on a loaded machine), cost and tau_residual_Nm.
    """
    runs: list[tuple[str, bool, int]] = []
    for e in expand_variants:
        runs += [("cold", e, c) for c in range(1, calls + 1)]
    if warm_start is not None:
        try:
            get_planner(warm_start, **(warm_start_options or {}))
            runs.append(("warm", warm_expand, 0))
        except UnknownPlannerError:
            pass
    rows: list[dict[str, Any]] = []
    for N in Ns:
        for start, expand, call in runs:
            opts: dict[str, Any] = {"mode": mode, "N": int(N), "scheme": scheme, "expand": expand}
            if start == "warm":
                opts.update(warm_start=warm_start, warm_start_options=dict(warm_start_options or {}))
            if call == 1:
                clear_cache()
            c0 = time.process_time()
            plan = get_planner("collocation", **opts).plan(problem, Budget(time_limit_s=time_limit_s))
            cpu = time.process_time() - c0
            st = plan.stats
            ev = st.get("eval_time_s", {})
            iters = int(st.get("iterations", 0))
            rows.append({
                "N": int(N), "mode": mode, "scheme": scheme, "start": start, "call": call, "expand": expand,
                "nlp_cached": st.get("nlp_cached"),
                "status": plan.status.value, "ipopt_status": st.get("ipopt_status"), "iterations": iters,
                "n_variables": st.get("n_variables"), "n_constraints": st.get("n_constraints"),
                "build_time_s": st.get("build_time_s", math.nan),
                "solver_setup_time_s": st.get("solver_setup_time_s", math.nan),
                "ipopt_time_s": st.get("ipopt_time_s", math.nan),
                "ms_per_iteration": 1e3 * st.get("ipopt_time_s", math.nan) / max(iters, 1),
                "eval_share": st.get("eval_share", math.nan),
                **{f"t_{k}_s": ev.get(k, math.nan) for k in EVAL_KEYS},
                "warm_start_time_s": st.get("warm_start_time_s", 0.0),
                "total_time_s": st.get("solve_time_s", math.nan), "cpu_time_s": cpu,
                "cost": plan.cost, "tau_residual_Nm": st.get("tau_residual_Nm", math.nan),
            })
    return rows


__all__ = ["collocation_timings"]

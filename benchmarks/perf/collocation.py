"""``liftbench perf collocation``: where direct collocation spends its time.

From :func:`planners.optimisation.collocation.collocation_timings` on ``thesis-lift`` (dynamic mode,
Hermite-Simpson) for N = 25, 50, 100 (``--quick``: N = 10): a cold start (straight line in
joint space) with CasADi's ``expand`` on (the MX graph expanded to SX before the solve) and
off, and a warm start from ``dijkstra`` (expand on). Per run: NLP build time, solver set-up
time (``nlpsol``, including the expansion), Ipopt time, iterations, the share of Ipopt's time
spent in CasADi's function and derivative evaluations (``eval_share``, from Ipopt's timing
statistics), the evaluation time per kind, and the total time of the planner call.

Ratios, per N: ``expand_speedup_ipopt`` = Ipopt time without expand / with it (the evaluation
speed-up), ``expand_speedup_total`` = the same for the whole call (the expansion's set-up
included); ``warm_iteration_ratio`` = cold iterations / warm iterations and
``warm_speedup_total`` = cold total time / warm total time (the warm start's own planner call
included), both with expand on. Code generation (CasADi ``codegen`` compiled with a C
compiler at run time) is not an option of the planner and is not measured here.
"""

from __future__ import annotations

import math
from typing import Any

SCENARIO = "thesis-lift"
NS = (25, 50, 100)
QUICK_NS = (10,)


def _ratio(a: Any, b: Any) -> float:
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return math.nan
    return a / b if b > 0 and math.isfinite(a) and math.isfinite(b) else math.nan


def perf_collocation(quick: bool = False) -> list[dict]:
    """Rows of the collocation section (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from planners.optimisation.collocation import collocation_timings

    problem = load_scenario(SCENARIO)
    # first calls (CasADi function construction paths, Ipopt's shared library) outside the figures
    collocation_timings(problem, Ns=(5,), warm_start=None, expand_variants=(True, False), time_limit_s=30.0)
    runs = collocation_timings(problem, Ns=QUICK_NS if quick else NS, time_limit_s=30.0 if quick else 120.0)
    rows: list[dict] = []
    for r in runs:
        label = f"{r['start']}" + ("" if r["start"] == "warm" else f", expand={'on' if r['expand'] else 'off'}")
        rows.append({"section": "collocation", "case": f"{SCENARIO}:N={r['N']}", "run": label, **r})
    for N in dict.fromkeys(r["N"] for r in runs):
        by = {(r["start"], bool(r["expand"])): r for r in rows if r["N"] == N}
        on, off, warm = by.get(("cold", True)), by.get(("cold", False)), by.get(("warm", True))
        if on is not None and off is not None:
            on["expand_speedup_ipopt"] = _ratio(off["ipopt_time_s"], on["ipopt_time_s"])
            on["expand_speedup_total"] = _ratio(off["total_time_s"], on["total_time_s"])
        if on is not None and warm is not None:
            warm["warm_iteration_ratio"] = _ratio(on["iterations"], warm["iterations"])
            warm["warm_speedup_ipopt"] = _ratio(on["ipopt_time_s"], warm["ipopt_time_s"])
            warm["warm_speedup_total"] = _ratio(on["total_time_s"], warm["total_time_s"])
    return rows


def format_collocation(rows: list[dict]) -> str:
    """The collocation section as a table."""
    from benchmarks.perf.common import _fmt

    lines = [f"[collocation] {SCENARIO}, dynamic mode, Hermite-Simpson: build / set-up / Ipopt",
             f"  {'case':<18} {'run':<17} {'status':<11} {'iters':>5} {'build s':>8} {'setup s':>8} "
             f"{'ipopt s':>8} {'ms/iter':>8} {'eval %':>6} {'total s':>8}  ratios"]
    for r in rows:
        ratios = [f"{k} {_fmt(r[k])}" for k in ("expand_speedup_ipopt", "expand_speedup_total",
                                                 "warm_iteration_ratio", "warm_speedup_ipopt",
                                                 "warm_speedup_total") if k in r]
        share = r.get("eval_share")
        lines.append(f"  {r['case']:<18} {r['run']:<17} {r.get('status')!s:<11} {_fmt(r.get('iterations')):>5} "
                     f"{_fmt(r.get('build_time_s')):>8} {_fmt(r.get('solver_setup_time_s')):>8} "
                     f"{_fmt(r.get('ipopt_time_s')):>8} {_fmt(r.get('ms_per_iteration')):>8} "
                     f"{_fmt(100 * share if isinstance(share, float) else share):>6} "
                     f"{_fmt(r.get('total_time_s')):>8}  " + ", ".join(ratios))
    lines.append("  eval % = share of Ipopt's time in CasADi function + derivative evaluation; "
                 "warm total includes the warm-start planner; code generation not measured")
    return "\n".join(lines)

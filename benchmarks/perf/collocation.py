"""``liftbench perf collocation``: where direct collocation spends its time, first and repeated calls.

From :func:`planners.optimisation.collocation.collocation_timings` on ``thesis-lift`` (dynamic mode,
Hermite-Simpson) for N = 25, 50, 100 (``--quick``: N = 10): cold starts (straight line in joint
space) with CasADi's ``expand`` on (the MX graph expanded to SX before the solve) and off, each
called twice in a row: call 1 on an empty NLP cache (graph, derivatives and expansion built),
call 2 on the cached solver (what a long-lived runner worker pays from its second problem on);
then a warm start from ``dijkstra``. Per run: NLP build time, solver set-up time (``nlpsol``,
including the expansion; 0 when cached), Ipopt time, iterations, the share of Ipopt's time spent
in CasADi's function and derivative evaluations (``eval_share``), the evaluation time per kind,
the total (wall) time of the planner call and its process CPU time.

Ratios, per N: on the call-1 expand-on row, ``expand_speedup_ipopt`` = Ipopt time without expand /
with it and ``expand_speedup_total`` = the same for the whole call; on the call-2 expand-on row,
``expand_speedup_cached`` = total time without expand / with it, both cached (what decides the
default), and ``cache_speedup`` = call-1 total / call-2 total (what building once buys); on the
warm row, ``warm_iteration_ratio`` = cold iterations / warm iterations and ``warm_speedup_total``
= cold (cached) total time / warm total time (the warm start's own planner call included).
"""

from __future__ import annotations

import math
from typing import Any

SCENARIO = "thesis-lift"
NS = (25, 50, 100)
QUICK_NS = (10,)
#: the issue's target: dynamic N = 50 on thesis-lift, end to end, from the second call in a process
TARGET_N = 50


def _ratio(a: Any, b: Any) -> float:
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return math.nan
    return a / b if b > 0 and math.isfinite(a) and math.isfinite(b) else math.nan


def _label(r: dict) -> str:
    if r["start"] == "warm":
        return "warm"
    return f"cold, expand={'on' if r['expand'] else 'off'}" + ("" if r["call"] == 1 else f", call {r['call']}")


def perf_collocation(quick: bool = False) -> list[dict]:
    """Rows of the collocation section (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from planners.optimisation.collocation import collocation_timings

    problem = load_scenario(SCENARIO)
    # first calls (CasADi's plugins, Ipopt's shared library) outside the figures
    collocation_timings(problem, Ns=(5,), warm_start=None, expand_variants=(True, False), time_limit_s=30.0, calls=1)
    runs = collocation_timings(problem, Ns=QUICK_NS if quick else NS, time_limit_s=30.0 if quick else 120.0,
                               warm_start_options={"resolution_deg": 10})
    rows: list[dict] = [{"section": "collocation", "case": f"{SCENARIO}:N={r['N']}", "run": _label(r), **r}
                        for r in runs]
    for N in dict.fromkeys(r["N"] for r in runs):
        by = {r["run"]: r for r in rows if r["N"] == N}
        on1, off1 = by.get("cold, expand=on"), by.get("cold, expand=off")
        on2, off2, warm = by.get("cold, expand=on, call 2"), by.get("cold, expand=off, call 2"), by.get("warm")
        if on1 is not None and off1 is not None:
            on1["expand_speedup_ipopt"] = _ratio(off1["ipopt_time_s"], on1["ipopt_time_s"])
            on1["expand_speedup_total"] = _ratio(off1["total_time_s"], on1["total_time_s"])
        if on2 is not None and off2 is not None:
            on2["expand_speedup_cached"] = _ratio(off2["total_time_s"], on2["total_time_s"])
        if on1 is not None and on2 is not None:
            on2["cache_speedup"] = _ratio(on1["total_time_s"], on2["total_time_s"])
        ref = on2 or on1
        if ref is not None and warm is not None:
            warm["warm_iteration_ratio"] = _ratio(ref["iterations"], warm["iterations"])
            warm["warm_speedup_ipopt"] = _ratio(ref["ipopt_time_s"], warm["ipopt_time_s"])
            warm["warm_speedup_total"] = _ratio(ref["total_time_s"], warm["total_time_s"])
    return rows


def format_collocation(rows: list[dict]) -> str:
    """The collocation section as a table."""
    from benchmarks.perf.common import _fmt

    lines = [f"[collocation] {SCENARIO}, dynamic mode, Hermite-Simpson: build / set-up / Ipopt, first and cached calls",
             f"  {'case':<18} {'run':<25} {'status':<11} {'iters':>5} {'build s':>8} {'setup s':>8} "
             f"{'ipopt s':>8} {'ms/iter':>8} {'eval %':>6} {'total s':>8} {'cpu s':>7}  ratios"]
    for r in rows:
        ratios = [f"{k} {_fmt(r[k])}" for k in ("expand_speedup_ipopt", "expand_speedup_total",
                                                 "expand_speedup_cached", "cache_speedup",
                                                 "warm_iteration_ratio", "warm_speedup_ipopt",
                                                 "warm_speedup_total") if k in r]
        share = r.get("eval_share")
        lines.append(f"  {r['case']:<18} {r['run']:<25} {r.get('status')!s:<11} {_fmt(r.get('iterations')):>5} "
                     f"{_fmt(r.get('build_time_s')):>8} {_fmt(r.get('solver_setup_time_s')):>8} "
                     f"{_fmt(r.get('ipopt_time_s')):>8} {_fmt(r.get('ms_per_iteration')):>8} "
                     f"{_fmt(100 * share if isinstance(share, float) else share):>6} "
                     f"{_fmt(r.get('total_time_s')):>8} {_fmt(r.get('cpu_time_s')):>7}  " + ", ".join(ratios))
    lines.append("  eval % = share of Ipopt's time in CasADi function + derivative evaluation; call 2 reuses the "
                 "solver built by call 1; warm total includes the warm-start planner")
    return "\n".join(lines)

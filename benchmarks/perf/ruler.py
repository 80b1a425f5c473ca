"""``liftbench perf ruler``: the dynamic ruler's time per path and its error against a 4x finer grid.

Paths: on every shipped scenario, ``dijkstra``'s path (10 deg lattice) through the evaluator's
executed-path construction (:func:`benchmarks.metrics.executed_path`: its checked B-spline fit).
For each path, two durations:

* ``T`` -- the scenario's own duration, as the evaluator scores it (when T is shorter than the
  path's time-optimal duration, the ruler scores the TOPP-RA timing and no NLP is solved);
* ``1.25 T_min`` -- a duration the path can keep, so that the energy-optimal NLP runs.

Columns: ``time_s`` (whole ruler call, TOPP-RA included, best of ``REPEATS``), ``nlp_time_s`` (the
NLP solves and their dense checks only, best of the same calls), ``cost`` at the default grid
(:data:`dynamics.ruler.DEFAULT_INTERVALS`) and ``cost_fine`` at 4x as many intervals (the same grid
construction, so its end grading is 4x finer too), ``error`` = |cost / cost_fine - 1``, the status,
whether verified, solves and refinements. Times are wall times on a possibly shared machine: read
them with the load in mind.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

SCENARIOS = ("two-link", "thesis-lift", "heavy-lift", "shelf")
QUICK_SCENARIOS = ("two-link",)
REPEATS = 3


def _path(problem: Any) -> Any:
    from benchmarks.metrics import EVAL_SMOOTH, executed_path
    from planners.base import Budget, get_planner

    plan = get_planner("dijkstra", resolution_deg=10).plan(problem, Budget(time_limit_s=120))
    if not plan.solved:
        raise RuntimeError(f"dijkstra found no path on {problem.name}: {plan.message}")
    step = min(problem.cost_step_rad, problem.motion_resolution_rad)
    return executed_path(problem, plan, np.asarray(plan.waypoints, dtype=float), EVAL_SMOOTH, step)


def perf_ruler(quick: bool = False) -> list[dict]:
    """Rows per scenario x duration (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from dynamics.ruler import DEFAULT_INTERVALS, dynamic_ruler

    rows: list[dict] = []
    for name in (QUICK_SCENARIOS if quick else SCENARIOS):
        pb = load_scenario(name)
        path = _path(pb)

        def run(T: float, N: int, pb: Any = pb, path: Any = path) -> Any:
            return dynamic_ruler(pb.arm, path, T, pb.qd_max, pb.qdd_max, pb.tau_max,
                                 torque_weight=pb.torque_weight, intervals=N)

        first = run(pb.duration_s, DEFAULT_INTERVALS)  # also warms up imports and the NLP cache
        t_min = first.min_duration_s
        for label, T in (("T", pb.duration_s), ("1.25 T_min", 1.25 * t_min)):
            if not np.isfinite(T):
                rows.append({"section": "ruler", "case": f"{name}:{label}", "status": first.status.value,
                             "reason": first.reason})
                continue
            run(T, DEFAULT_INTERVALS)
            best, best_nlp, res = np.inf, np.inf, None
            for _ in range(1 if quick else REPEATS):
                t0 = time.perf_counter()
                res = run(T, DEFAULT_INTERVALS)
                best = min(best, time.perf_counter() - t0)
                best_nlp = min(best_nlp, res.solve_time_s)
            fine = run(T, 4 * DEFAULT_INTERVALS)
            err = abs(res.cost / fine.cost - 1.0) if res.found and fine.found else float("nan")
            rows.append({"section": "ruler", "case": f"{name}:{label}", "scenario": name, "duration": label,
                         "T_s": T, "min_duration_s": t_min, "scored_on": res.scored_on,
                         "status": res.status.value, "verified": res.verified, "time_s": best,
                         "nlp_time_s": best_nlp, "solves": res.solves, "refinements": res.refinements,
                         "intervals": DEFAULT_INTERVALS, "cost": res.cost, "cost_fine": fine.cost, "error": err,
                         "globally_optimal": res.globally_optimal, "reason": res.reason})
    return rows


def format_ruler(rows: list[dict]) -> str:
    """The ruler section as a table."""
    from benchmarks.perf.common import _fmt

    lines = ["[ruler] dynamic ruler per path (dijkstra@10deg + B-spline), default grid vs 4x finer",
             f"  {'case':<26} {'scored on':<26} {'time s':>8} {'nlp s':>8} {'solves':>6} {'cost':>10} "
             f"{'error':>9} {'verified':>8}"]
    for r in rows:
        lines.append(f"  {r['case']:<26} {r.get('scored_on', '')!s:<26} {_fmt(r.get('time_s')):>8} "
                     f"{_fmt(r.get('nlp_time_s')):>8} {_fmt(r.get('solves')):>6} {_fmt(r.get('cost')):>10} "
                     f"{_fmt(r.get('error')):>9} {r.get('verified', '')!s:>8}")
    lines.append("  error = |cost / cost at 4x the intervals - 1|; time includes TOPP-RA, nlp s the NLP solves "
                 "and their dense checks")
    return "\n".join(lines)

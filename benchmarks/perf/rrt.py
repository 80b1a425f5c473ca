"""``liftbench perf rrt``: the price of the Python torque objective inside OMPL's RRT*.

On ``thesis-lift``, RRT* with the static torque objective (a Python ``motionCost`` override
evaluating the compiled closed form) against OMPL's built-in C++ path-length objective, with
the same validity checking, in two planner settings: OMPL's defaults (k-nearest rewiring)
and ``k_nearest=False`` (rewiring within the r-disc, fewer neighbours hence fewer cost
calls). Three measurements:

* ``equal-time`` -- :func:`planners.sampling.ompl_measure.rrt_iteration_rates`: iterations per second
  over the same wall time (``RATE_SECONDS``) for ``length``, ``python_length`` (path length
  by a Python callback: the dispatch alone) and ``static``. The C++ objective grows a larger
  tree in that time, and an RRT* iteration costs more in a larger tree, so this ratio
  flatters the Python objective;
* ``equal-iterations`` -- the planner run to the same iteration count (``ITERATIONS``) with
  each objective: the ratio of OMPL solve times at equal tree size (the stricter figure);
* ``motion-cost-call`` -- :func:`planners.sampling.ompl_measure.motion_cost_call_times`: microseconds
  per ``motionCost`` call made from C++ for each way of computing it.

``ratio_vs_length`` is (our iterations per second) / (path-length iterations per second),
the target being >= 0.5.

``<scenario>:motion-check`` rows (shelf and thesis-lift) --
:func:`planners.sampling.ompl_measure.motion_check_rates`: RRT* (static objective) iterations
per second over the same wall time with the certified motion check against the old 1-degree
sampled check (a compiled reference kept for this only); ``ratio_certified_to_sampled``, target
>= 0.8.
"""

from __future__ import annotations

from typing import Any

SCENARIO = "thesis-lift"
RATE_SECONDS = 3.0
QUICK_RATE_SECONDS = 0.3
ITERATIONS = 2000
QUICK_ITERATIONS = 200
CONFIGS: dict[str, dict[str, Any]] = {"ompl-defaults": {}, "k_nearest=False": {"k_nearest": False}}
MOTION_CHECK_SCENARIOS = ("shelf", "thesis-lift")


def _equal_iterations(problem: Any, iterations: int, seed: int, **options: Any) -> dict[str, dict[str, Any]]:
    from planners.base import Budget, get_planner

    out = {}
    for objective in ("length", "static"):
        plan = get_planner("rrtstar", objective=objective, **options).plan(
            problem, Budget(time_limit_s=600.0, max_iterations=iterations, seed=seed))
        s = plan.stats
        its = int(s["iterations"])
        out[objective] = {"iterations": its, "time_s": s["ompl_solve_time_s"],
                          "iterations_per_s": its / s["ompl_solve_time_s"], "vertices": s.get("vertices"),
                          "motion_cost_calls": s.get("motion_cost_calls"),
                          "calls_per_iteration": None if s.get("motion_cost_calls") is None
                          else s["motion_cost_calls"] / max(its, 1),
                          "status": plan.status.value, "static_cost": plan.cost}
    return out


def perf_rrt(quick: bool = False, seed: int = 0) -> list[dict]:
    """Rows of the rrt section (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from planners.sampling.ompl_measure import motion_cost_call_times, rrt_iteration_rates

    problem = load_scenario(SCENARIO)
    seconds = QUICK_RATE_SECONDS if quick else RATE_SECONDS
    iterations = QUICK_ITERATIONS if quick else ITERATIONS
    _equal_iterations(problem, 50, seed)  # compile / import everything once
    rows: list[dict] = []
    for config, opts in CONFIGS.items():
        r = rrt_iteration_rates(problem, seconds, seed, "rrtstar", **opts)
        ref = r["length"]["iterations_per_s"]
        for objective in ("length", "python_length", "static"):
            e = r[objective]
            rows.append({"section": "rrt", "case": f"{config}:equal-time", "config": config, "objective": objective,
                         "seconds": seconds, "iterations": e["iterations"], "iterations_per_s": e["iterations_per_s"],
                         "vertices": e["vertices"], "motion_cost_calls": e["motion_cost_calls"],
                         "calls_per_iteration": e["calls_per_iteration"], "motion_checks": e["motion_checks"],
                         "status": e["status"], "static_cost": e["static_cost"],
                         "ratio_vs_length": e["iterations_per_s"] / ref})
        eq = _equal_iterations(problem, iterations, seed, **opts)
        for objective, e in eq.items():
            rows.append({"section": "rrt", "case": f"{config}:equal-iterations", "config": config,
                         "objective": objective, "iterations": e["iterations"], "time_s": e["time_s"],
                         "iterations_per_s": e["iterations_per_s"], "vertices": e["vertices"],
                         "motion_cost_calls": e["motion_cost_calls"], "calls_per_iteration": e["calls_per_iteration"],
                         "status": e["status"], "static_cost": e["static_cost"],
                         "ratio_vs_length": e["iterations_per_s"] / eq["length"]["iterations_per_s"]})
    from planners.sampling.ompl_measure import motion_check_rates

    for scen in MOTION_CHECK_SCENARIOS:
        r = motion_check_rates(load_scenario(scen), seconds, seed)
        for check in ("sampled_reference", "certified"):
            e = r[check]
            rows.append({"section": "rrt", "case": f"{scen}:motion-check", "config": "ompl-defaults",
                         "objective": "static", "motion_check": check, "seconds": seconds,
                         "iterations": e["iterations"], "iterations_per_s": e["iterations_per_s"],
                         "vertices": e["vertices"], "motion_checks": e["motion_checks"], "status": e["status"],
                         "static_cost": e["static_cost"],
                         "ratio_certified_to_sampled": r["ratio_certified_to_sampled"]})
    calls = motion_cost_call_times(problem, 2000 if quick else 20000, seed)
    for variant, us in calls.items():
        rows.append({"section": "rrt", "case": "motion-cost-call", "config": "PathGeometric.cost",
                     "objective": variant, "us_per_call": us, "slowdown_vs_cpp_length": us / calls["length"]})
    return rows


def format_rrt(rows: list[dict]) -> str:
    """The rrt section as a table."""
    from benchmarks.perf.common import _fmt

    lines = [f"[rrt] RRT* on {SCENARIO}: torque objective (Python motionCost) vs OMPL's C++ path length",
             f"  {'case':<34} {'objective':<16} {'iters':>7} {'iters/s':>9} {'calls/iter':>10} {'ratio':>7}"]
    for r in rows:
        if r["case"] == "motion-cost-call" or r["case"].endswith(":motion-check"):
            continue
        lines.append(f"  {r['case']:<34} {r['objective']:<16} {_fmt(r.get('iterations')):>7} "
                     f"{_fmt(r.get('iterations_per_s')):>9} {_fmt(r.get('calls_per_iteration')):>10} "
                     f"{_fmt(r.get('ratio_vs_length')):>7}")
    calls = [r for r in rows if r["case"] == "motion-cost-call"]
    if calls:
        lines.append("  motionCost call from C++ (us; x C++ path length): "
                     + ", ".join(f"{r['objective']} {_fmt(r['us_per_call'])} ({_fmt(r['slowdown_vs_cpp_length'])}x)"
                                 for r in calls))
    lines.append("  ratio = iterations/s / path-length iterations/s (target >= 0.5)")
    checks = [r for r in rows if r["case"].endswith(":motion-check")]
    if checks:
        lines.append("  motion check (static objective, equal time): "
                     + ", ".join(f"{r['case'].split(':')[0]} {r['motion_check']} {_fmt(r['iterations_per_s'])} it/s"
                                 for r in checks))
        lines.append("  certified / sampled iterations/s (target >= 0.8): "
                     + ", ".join(f"{r['case'].split(':')[0]} {_fmt(r['ratio_certified_to_sampled'])}"
                                 for r in checks if r["motion_check"] == "certified"))
    return "\n".join(lines)

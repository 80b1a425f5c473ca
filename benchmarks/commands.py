"""``liftbench list``, ``show`` and ``plan``."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from benchmarks.errors import LiftbenchError
from benchmarks.scenarios import list_scenarios, load_scenario
from planners.base import Budget, available_planners, get_planner, parse_option_value, planner_info


def parse_sets(items: list[str]) -> dict:
    """``["a=1", "b=[1,2]"]`` -> ``{"a": 1, "b": [1, 2]}``."""
    out = {}
    for item in items:
        if "=" not in item:
            raise LiftbenchError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_option_value(v.strip())
    return out


def cmd_list(args: argparse.Namespace) -> int:
    print("Scenarios:")
    for name in list_scenarios():
        p = load_scenario(name)
        print(f"  {name:<14} n={p.n}  payload {p.arm.payload:g} kg  {p.description}")
    print("\nPlanners (options with defaults):")
    from planners.base import _UNAVAILABLE

    for name in available_planners():
        info = planner_info(name)
        flags = [f for f in ("anytime", "exact_on_discretisation", "stochastic") if info[f]]
        if info.get("supports_max_iterations"):
            flags.append("max_iterations")
        print(f"  {name:<18} {info['summary']}" + (f"  [{', '.join(flags)}]" if flags else ""))
        opts = ", ".join(f"{k}={v!r}" for k, v in info["options"].items())
        print(f"  {'':<18}   {opts}")
    for name, hint in _UNAVAILABLE.items():
        print(f"  {name:<18} (not available: {hint})")
    from benchmarks.families import list_families, load_family

    print("\nFamilies (liftbench generate FAMILY --count N --seed S --out DIR):")
    for name in list_families():
        print(f"  {name:<14} {load_family(name).description}")
    try:
        from benchmarks.suites import list_suites
    except ImportError:
        return 0
    print("\nSuites:")
    for name, desc in list_suites():
        print(f"  {name:<18} {desc}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    problem = load_scenario(args.scenario)
    print(problem.describe())
    if args.plot:
        from benchmarks.report.arm_plots import plot_problem

        plot_problem(problem, args.plot)
        print(f"wrote {args.plot}")
    return 0


def plan_summary(plan, seconds: float) -> str:
    """A few readable lines about a plan (degrees at this edge)."""
    lines = [f"planner {plan.planner}: {plan.status.value}" + (f" ({plan.message})" if plan.message else "")]
    if plan.waypoints is not None:
        lines.append(f"  own cost {plan.cost:.6g}   waypoints {len(plan.waypoints)}")
    keys = ("expanded", "generated", "reopened", "iterations", "lattice_nodes", "build_time_s", "search_time_s")
    shown = {k: plan.stats[k] for k in keys if k in plan.stats}
    if shown:
        lines.append("  " + "   ".join(f"{k} {_fmt(v)}" for k, v in shown.items()))
    lines.append(f"  wall time {seconds:.3f} s")
    if plan.waypoints is not None and len(plan.waypoints):
        w = np.rad2deg(plan.waypoints)
        lines.append(f"  start {np.round(w[0], 2).tolist()} deg -> goal {np.round(w[-1], 2).tolist()} deg")
    return "\n".join(lines)


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def cmd_plan(args: argparse.Namespace) -> int:
    import time

    problem = load_scenario(args.scenario)
    planner = get_planner(args.planner, **parse_sets(args.set))
    max_it = getattr(args, "max_iterations", None)
    if max_it is not None:
        from benchmarks.suites import max_iterations_refusal

        refusal = max_iterations_refusal(args.planner)
        if refusal:
            raise LiftbenchError(f"--max-iterations: {refusal}")
        if max_it < 1:
            raise LiftbenchError(f"--max-iterations must be a positive integer, got {max_it}")
    budget = Budget(time_limit_s=args.time_limit, seed=args.seed, max_iterations=max_it, verbose=args.verbose)
    t0 = time.perf_counter()
    plan = planner.plan(problem, budget)
    seconds = time.perf_counter() - t0
    if args.json:
        out = plan.to_dict()
        out["scenario"] = problem.name
        try:
            from benchmarks.metrics import evaluate

            out["metrics"] = {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                              for k, v in evaluate(problem, plan).items()}
        except ImportError:
            pass
        json.dump(out, sys.stdout, default=_json_default)
        sys.stdout.write("\n")
    else:
        print(plan_summary(plan, seconds))
        try:
            from benchmarks.metrics import evaluate
        except ImportError:
            evaluate = None
        if evaluate is not None and plan.solved:
            m = evaluate(problem, plan)
            keys = [k for k in ("static_cost", "dynamic_cost_N2m2s", "dynamic_duration_s", "min_duration_s",
                                "feasible_at_T", "valid") if k in m]
            print("  evaluated: " + "   ".join(f"{k} {_fmt(m[k])}" for k in keys))
            if m.get("invalid_reason"):
                print(f"  invalid_path: the delivered path is not certified valid: {m['invalid_reason']}")
    if args.plot and plan.solved:
        from benchmarks.report.arm_plots import plot_plan_strobe

        plot_plan_strobe(problem, {plan.planner: plan}, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr if args.json else sys.stdout)
    if args.animate and plan.solved:
        from benchmarks.report.animation import animate_plan

        animate_plan(problem, plan, args.animate)
        print(f"wrote {args.animate}", file=sys.stderr if args.json else sys.stdout)
    return 0 if plan.solved else 1


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)

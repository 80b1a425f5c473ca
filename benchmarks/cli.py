"""The ``liftbench`` command line: parsing lives here, the work in the modules each command names.

Angles at this edge are degrees; everything behind it is SI and radians.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from benchmarks.errors import LiftbenchError
from planners.base import PlannerError

# command -> "module:function"; each function takes the parsed argparse.Namespace and returns an exit code.
COMMANDS = {
    "list": "benchmarks.commands:cmd_list",
    "show": "benchmarks.commands:cmd_show",
    "plan": "benchmarks.commands:cmd_plan",
    "run": "benchmarks.runner:cmd_run",
    "report": "benchmarks.report.command:cmd_report",
    "compare": "benchmarks.report.compare:cmd_compare",
    "thesis": "benchmarks.report.thesis:cmd_thesis",
    "perf": "benchmarks.perf.command:cmd_perf",
    "arena": "benchmarks.report.arena:cmd_arena",
    "optimum": "benchmarks.optimum:cmd_optimum",
    "generate": "benchmarks.families:cmd_generate",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="liftbench",
        description="Compare path planners for a weightlifting arm on torque cost, optimality and runtime.",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="let OMPL / Ipopt print their own logs")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sub.add_parser("list", help="scenarios, planners (with options and defaults) and suites")

    s = sub.add_parser("show", help="print a scenario's problem")
    s.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    s.add_argument("--plot", metavar="FILE", help="draw the arm at start and goal with the obstacles (PNG)")

    s = sub.add_parser("plan", help="run one planner on one scenario")
    s.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    s.add_argument("--planner", required=True, help="planner name (see `liftbench list`)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="planner option (JSON value), repeatable, e.g. --set resolution_deg=3")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--time-limit", type=float, default=30.0, metavar="S", help="seconds (default 30)")
    s.add_argument("--max-iterations", type=int, metavar="N",
                   help="iteration cap (planner-defined: OMPL iterations, lattice expansions, Ipopt iterations)")
    s.add_argument("--json", action="store_true", help="print the whole plan as JSON on stdout")
    s.add_argument("--plot", metavar="FILE", help="strobe picture of the plan (PNG/SVG/PDF)")
    s.add_argument("--animate", metavar="FILE", help="GIF of the arm lifting along the timed trajectory")

    s = sub.add_parser("run", help="run a benchmark suite (default: the quick built-in suite)")
    s.add_argument("suite", nargs="?", help="suite name or TOML file (default: default)")
    s.add_argument("--scenarios", help="comma-separated scenario names (overrides the suite)")
    s.add_argument("--planners", help="comma-separated planner names or suite labels (overrides the suite)")
    s.add_argument("--seeds", type=int, help="number of seeds per run (overrides the suite)")
    s.add_argument("--time-limit", type=float, metavar="S", help="seconds per run (overrides the suite)")
    s.add_argument("--max-iterations", type=int, metavar="N",
                   help="iteration cap per run (overrides the suite; refused for planners that cannot honour it)")
    s.add_argument("--jobs", type=int, help="local worker processes (default: number of cores)")
    s.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler address, or 'local' for a LocalCluster")
    s.add_argument("--out", metavar="DIR", help="run directory (default results/runs/<timestamp>-<suite>)")
    s.add_argument("--resume", metavar="DIR", help="finish an interrupted run in DIR")
    s.add_argument("--force", action="store_true", help="write into an existing run directory of another suite")

    s = sub.add_parser("report", help="tables (and plots) of a run directory")
    s.add_argument("dir", help="run directory")
    s.add_argument("--plots", action="store_true", help="write the figures next to the tables")
    s.add_argument("--format", default="png", choices=["png", "svg", "pdf"], help="figure format")
    s.add_argument("--ompl-log", metavar="FILE", help="also write an OMPL benchmark log (Planner Arena)")
    s.add_argument("--headline", metavar="FILE",
                   help="also write the README's results tables (planner x scenario, Markdown) to FILE")

    s = sub.add_parser("compare", help="what changed between two run directories (verdict per problem and label)")
    s.add_argument("dir_a", metavar="DIR_A", help="baseline run directory")
    s.add_argument("dir_b", metavar="DIR_B", help="run directory compared against the baseline")
    s.add_argument("--metric", metavar="M,...",
                   help="comma-separated runs.csv metrics (default static_cost,static_cost_smoothed,"
                        "dynamic_cost_N2m2s,min_duration_s)")
    s.add_argument("--out", action="append", metavar="FILE", help="also write FILE (.csv or .md), repeatable")
    s.add_argument("--fail-on-worse", action="store_true", help="exit code 1 when anything got worse")
    s.add_argument("--alpha", type=float, default=0.05, help="significance level (default 0.05)")
    s.add_argument("--rtol", type=float, default=1e-9,
                   help="samples equal value for value within this relative tolerance are the same (default 1e-9)")

    s = sub.add_parser("thesis", help="reproduce the thesis's worked examples")
    s.add_argument("--out", default="results/thesis", metavar="DIR", help="output directory")

    s = sub.add_parser("perf", help="speed against reference implementations, as ratios")
    s.add_argument("what", nargs="?", default="all",
                   choices=["grid", "optimality", "dynamics", "collocation", "rrt", "toppra", "ruler", "families",
                            "suite", "all"])
    s.add_argument("--json", action="store_true", help="print the figures as JSON")
    s.add_argument("--quick", action="store_true", help="small sizes only (for tests)")
    s.add_argument("--out", metavar="FILE",
                   help="CSV output (default results/perf.csv; with --quick a run directory "
                        "results/runs/<timestamp>-perf-quick/perf.csv, never the committed results/perf.csv)")

    s = sub.add_parser("optimum", help="estimate a scenario's continuous optimum (fast marching + Richardson)")
    s.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    s.add_argument("--resolutions", default="4.5,3,2", metavar="DEG,DEG,DEG",
                   help="three fast marching spacings in a constant ratio, coarsest first (default 4.5,3,2)")
    s.add_argument("--no-polish", action="store_true", help="skip the collocation polish of the finest path")
    s.add_argument("--json", action="store_true", help="print the estimate as JSON on stdout")
    s.add_argument("--plot", metavar="FILE",
                   help="also draw static cost against resolution (dijkstra full / extended, fast_marching) "
                        "with the estimate's band (PNG/SVG/PDF)")
    s.add_argument("--plot-resolutions", default="6,5,4,3,2", metavar="DEG,...",
                   help="resolutions of the figure (default 6,5,4,3,2)")

    s = sub.add_parser("generate", help="scenario files drawn from a problem family")
    s.add_argument("family", help="shipped family name (benchmarks/families/) or path to a family TOML file")
    s.add_argument("--count", type=int, required=True, help="number of scenarios")
    s.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    s.add_argument("--out", required=True, metavar="DIR", help="directory for the TOML files and parameters.csv")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (the files do not depend on it)")

    s = sub.add_parser("arena", help="open a run directory in Planner Arena")
    s.add_argument("dir", help="run directory")
    s.add_argument("--port", type=int, default=8888)
    s.add_argument("--no-browser", action="store_true", help="do not open a web browser")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from benchmarks.logs import configure_logging

    configure_logging(verbose=args.verbose)
    mod, func = COMMANDS[args.command].split(":")
    try:
        from benchmarks.suites import load_plugins

        load_plugins()  # LIFTBENCH_PLUGINS: user modules that register planners
        handler = getattr(importlib.import_module(mod), func)
        return int(handler(args) or 0)
    except (LiftbenchError, PlannerError) as exc:
        print(f"liftbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("liftbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `liftbench report DIR | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())

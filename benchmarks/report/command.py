"""``liftbench report DIR``: the terminal summary, the timing audit, summary.md, and on request the
headline tables, the family statistics, the figures and the OMPL log of a run directory."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.report.families import family_tables, format_family_summary, has_families, write_family_report
from benchmarks.report.headline import headline_markdown
from benchmarks.report.summary import format_summary, load_run, write_summary_md
from benchmarks.report.timing_audit import format_timing_audit, timing_audit


def cmd_report(args: argparse.Namespace) -> int:
    """``liftbench report DIR [--plots] [--format F] [--ompl-log FILE] [--headline FILE]``."""
    run = load_run(args.dir)
    print(format_summary(run))
    print("\n" + format_timing_audit(timing_audit(run.runs)))
    path = write_summary_md(run.dir, run)
    print(f"\nwrote {path}")
    if getattr(args, "headline", None):
        Path(args.headline).parent.mkdir(parents=True, exist_ok=True)
        Path(args.headline).write_text(headline_markdown(run))
        print(f"wrote {args.headline}")
    fmt = getattr(args, "format", "png")
    if has_families(run.runs):
        print(format_family_summary(family_tables(run.runs)[0]))
        for p in write_family_report(run, plots=bool(getattr(args, "plots", False)), fmt=fmt):
            print(f"wrote {p}")
    if getattr(args, "plots", False):
        from benchmarks.report.run_plots import plot_run  # matplotlib only when asked for

        for p in plot_run(run.dir, fmt) or []:
            print(f"wrote {p}")
    if getattr(args, "ompl_log", None):
        from benchmarks.report.ompl_log import write_ompl_log

        for p in write_ompl_log(run.dir, args.ompl_log) or [args.ompl_log]:
            print(f"wrote {p}")
    return 0

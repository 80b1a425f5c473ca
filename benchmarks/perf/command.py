"""``liftbench perf``: speed and memory against reference implementations, printed as ratios.

One function per section, each ``(quick: bool) -> list[dict]`` returning rows that
carry at least ``section`` and ``case``; :data:`SECTIONS` maps a section name to
"module:function", imported on demand so a section whose module or dependency is
missing is reported, not fatal. ``what == "all"`` runs every section in order (grid, optimality,
dynamics, collocation, rrt, toppra, ruler, families, suite). After the sections, :func:`perf_targets` adds
one row per target of the issue (section ``targets``: measured ratio, target, met or not)
for the sections that ran. Rows go to the CSV file ``args.out`` (columns: the union of the
rows' keys; default :data:`COMMITTED_PERF` for ``all``, but with ``--quick`` or one section a run
directory ``results/runs/<timestamp>-perf-quick/`` (``-perf-SECTION/``) so that partial figures never
replace the committed ones, see :func:`perf_out_path`) and, with ``--json``, to stdout; each section
prints its own table (:data:`FORMATTERS`), the targets' summary last. With grid rows, a log-log plot of time
against lattice nodes is written next to the CSV (``results/perf_scaling.png``).
"""


from __future__ import annotations

import argparse
import csv
import datetime as _dt
import importlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from benchmarks.perf.common import _fmt
from benchmarks.perf.grid import plot_scaling
from benchmarks.perf.targets import perf_targets, targets_markdown

COMMITTED_PERF = Path("results/perf.csv")  # the committed figures (full sizes only)

# section name -> "module:function" (function(quick: bool) -> list[dict])
SECTIONS: dict[str, str] = {
    "grid": "benchmarks.perf.grid:perf_grid",
    "optimality": "benchmarks.perf.optimality:perf_optimality",
    "dynamics": "benchmarks.perf.dynamics:perf_dynamics",
    "collocation": "benchmarks.perf.collocation:perf_collocation",
    "rrt": "benchmarks.perf.rrt:perf_rrt",
    "toppra": "benchmarks.perf.toppra:perf_toppra",
    "ruler": "benchmarks.perf.ruler:perf_ruler",
    "families": "benchmarks.perf.families:perf_families",
    "suite": "benchmarks.perf.suite:perf_suite",
}

# section name -> "module:function" (function(rows) -> str) printing that section's table
FORMATTERS: dict[str, str] = {
    "grid": "benchmarks.perf.grid:_format_grid",
    "dynamics": "benchmarks.perf.dynamics:format_dynamics",
    "collocation": "benchmarks.perf.collocation:format_collocation",
    "rrt": "benchmarks.perf.rrt:format_rrt",
    "toppra": "benchmarks.perf.toppra:format_toppra",
    "ruler": "benchmarks.perf.ruler:format_ruler",
    "suite": "benchmarks.perf.suite:_format_suite",
    "families": "benchmarks.perf.families:format_families",
    "targets": "benchmarks.perf.targets:format_targets",
}


FAILED_SECTION = "failures"  # rows of sections that raised: (case = the section, status = the error)


def section_function(name: str) -> Callable[[bool], list[dict]]:
    """The function of a section, imported on demand; LiftbenchError when it is not available."""
    if name not in SECTIONS:
        raise LiftbenchError(f"unknown perf section {name!r}; sections: {', '.join(SECTIONS)}")
    mod, func = SECTIONS[name].split(":")
    try:
        return getattr(importlib.import_module(mod), func)
    except (ImportError, AttributeError) as exc:
        raise LiftbenchError(f"perf section {name!r} is not available ({exc})") from exc


def perf_out_path(out: str | Path | None, quick: bool, what: str = "all") -> Path:
    """Where ``liftbench perf`` writes its CSV (relative to the working directory).

    ``out`` when given; else :data:`COMMITTED_PERF` for a full ``all`` run, and a fresh run
    directory ``results/runs/<timestamp>-perf-quick/perf.csv`` for ``--quick`` (or
    ``...-perf-SECTION/`` for one section at full size: its rows alone would replace the committed
    table of every section). Quick figures are refused over the committed file (LiftbenchError).
    """
    if out is None:
        if not quick and what == "all":
            return COMMITTED_PERF
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        return Path("results") / "runs" / f"{stamp}-perf-{'quick' if quick else what}" / "perf.csv"
    path = Path(out)
    if quick and (path.resolve() == COMMITTED_PERF.resolve()
                  or path.resolve() == scaling_plot_path(COMMITTED_PERF).resolve()):
        raise LiftbenchError(f"--out {out}: --quick figures would replace the committed {COMMITTED_PERF}; "
                             "leave --out out (a run directory under results/runs/) or name another file")
    return path


def cmd_perf(args: argparse.Namespace) -> int:
    """``liftbench perf [SECTION|all] [--json] [--quick] [--out FILE]``."""
    what = getattr(args, "what", "all") or "all"
    quick = bool(getattr(args, "quick", False))
    out = perf_out_path(getattr(args, "out", None), quick, what)  # checked before the (long) measurements
    names = list(SECTIONS) if what == "all" else [what]
    rows: list[dict] = []
    skipped: dict[str, str] = {}
    failed: list[str] = []
    t_all = time.perf_counter()
    for i, name in enumerate(names, 1):
        try:
            fn = section_function(name)
        except LiftbenchError as exc:
            if what != "all":
                raise
            skipped[name] = str(exc)
            continue
        # progress on stderr (a full run takes ~12 min; stdout keeps the tables and --json its document)
        print(f"[perf] {name} ({i}/{len(names)}) ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            got = fn(quick)
        except Exception as exc:  # a failed section is a row; the rows of the others are kept
            failed.append(name)
            got = [{"section": FAILED_SECTION, "case": name, "status": f"failed: {type(exc).__name__}: {exc}",
                    "total_time_s": time.perf_counter() - t0}]
        rows.extend(got)
        print(f"[perf] {name} {'FAILED' if name in failed else 'done'} in {time.perf_counter() - t0:.1f} s "
              f"({time.perf_counter() - t_all:.0f} s so far)", file=sys.stderr, flush=True)
    rows.extend(perf_targets(rows))
    write_rows(rows, out)
    md = targets_path(out)
    md.write_text(targets_markdown(rows, _machine_line(rows)))
    plot = None
    if any(r.get("section") == "grid" and r.get("total_time_s") is not None for r in rows):
        plot = plot_scaling(rows, scaling_plot_path(out))
    if getattr(args, "json", False):
        json.dump({"rows": [_jsonable_row(r) for r in rows], "skipped": skipped,
                   "plot": None if plot is None else str(plot)}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_rows(rows))
        for name, why in skipped.items():
            print(f"(skipped {name}: {why})")
        print(f"wrote {out} (targets {md}" + (f", scaling plot {plot})" if plot else ")"))
    if failed:
        print(f"liftbench perf: section(s) {', '.join(failed)} failed (rows in section {FAILED_SECTION!r}); "
              "the other sections' rows were written", file=sys.stderr)
        return 1
    return 0


def targets_path(csv_path: Path) -> Path:
    """Where the targets' Markdown table goes: next to the CSV, ``<stem>_targets.md``."""
    return csv_path.with_name(f"{csv_path.stem}_targets.md")


def _machine_line(rows: list[dict] | None = None) -> str:
    """This machine in a few words (CPU model, cores), the load average when the run ended and, when the
    families section ran, its machine reference (the same work in every run: the absolute figures of two
    runs compare only as far as their references do)."""
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = f", load average {os.getloadavg()[0]:.1f} at the end" if hasattr(os, "getloadavg") else ""
    refs = [r["reference_s"] for r in rows or () if isinstance(r.get("reference_s"), float)]
    ref = (f"; machine reference (validity of 200 000 shelf configurations, one core) {min(refs):.3g} s"
           if refs else "")
    return f"{cpu or 'this machine'}, {os.cpu_count()} cores{load}{ref}"


def scaling_plot_path(csv_path: Path) -> Path:
    """Where the scaling plot goes: next to the CSV, ``<stem>_scaling.png`` (results/perf_scaling.png)."""
    return csv_path.with_name(f"{csv_path.stem}_scaling.png")


def write_rows(rows: list[dict], path: Path) -> None:
    """Rows to CSV; the columns are the union of the rows' keys, in order of first appearance."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: _csv_value(r.get(k)) for k in cols})


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return ""
    if isinstance(v, list | tuple | dict):
        return json.dumps(v)
    return v


def _jsonable_row(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def format_rows(rows: list[dict]) -> str:
    """A readable table per section (the grid section adds its ratios)."""
    lines = []
    for section in dict.fromkeys(r.get("section", "") for r in rows):
        srows = [r for r in rows if r.get("section") == section]
        fmt = None
        if section in FORMATTERS:
            mod, func = FORMATTERS[section].split(":")
            try:
                fmt = getattr(importlib.import_module(mod), func)
            except (ImportError, AttributeError):
                fmt = None
        if fmt is not None:
            lines.append(fmt(srows))
        else:
            lines.append(f"[{section}]")
            for r in srows:
                lines.append("  " + "  ".join(f"{k}={_fmt(v)}" for k, v in r.items() if k != "section"))
    return "\n".join(lines)

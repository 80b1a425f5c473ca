"""``liftbench run``: the run loop; every run of a suite in an isolated worker process, rows on disk as they finish.

The workers and their watchdog are in :mod:`benchmarks.pool` (process model, timeouts,
crashes, memory limit, Dask), what runs inside a worker in :mod:`benchmarks.worker`; this
module holds the run loop (:func:`run_suite`), the run directory (:class:`RunWriter`,
:func:`finalize`, ``meta.json``) and the command (:func:`cmd_run`).

Files (see ``benchmarks.tables`` for the columns): ``runs.csv`` and ``progress.csv`` get
each run's rows appended, flushed and fsynced when it finishes (after its
``paths/<run_id>.npz``); Ctrl-C, SIGTERM, SIGKILL or a power cut lose only the runs in
flight, and ``--resume DIR`` runs only the run ids not yet in ``runs.csv``. When every run is
done, the runner fills ``optimality_gap``, rewrites the tables sorted in the suite's order
(so a resumed run's tables equal an uninterrupted run's), and writes ``summary.csv``,
``summary.md`` and ``meta.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from benchmarks.pool import THREAD_ENV, DaskExecutor, WorkerPool
from benchmarks.suites import PLUGINS_ENV, RunSpec, Suite, load_suite, suite_from_meta, with_overrides
from benchmarks.tables import (
    PROGRESS_COLUMNS,
    RUNS_COLUMNS,
    append_rows,
    read_table,
    repair_tail,
    write_table,
)
from benchmarks.worker import (
    INVALID_PATH,
    RUNNER_STATUSES,
    SUCCESS_STATUSES,
    evaluate_plan,
    execute_run,
    utc_now,
    worker_main,
)

# re-exported: these lived here before the worker pool moved to benchmarks.pool / benchmarks.worker
__all__ = ["INVALID_PATH", "RUNNER_STATUSES", "SUCCESS_STATUSES", "DaskExecutor", "WorkerPool", "evaluate_plan",
           "execute_run", "worker_main"]

WARMUP_ENV = "LIFTBENCH_WARMUP"  # "0": no JIT warm-up in the workers
RUN_FILES = ("runs.csv", "progress.csv", "summary.csv", "summary.md", "meta.json", "optima.csv")
RUN_DIRS = ("paths", "logs")


# ====================================================================== run directory


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, default=str)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_meta(run_dir: Path) -> dict[str, Any] | None:
    p = Path(run_dir) / "meta.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LiftbenchError(f"{p}: unreadable ({exc})") from None


def done_run_ids(run_dir: Path) -> set[str]:
    """Run ids with a row in ``runs.csv`` (a half-written last line is cut first)."""
    p = Path(run_dir) / "runs.csv"
    if not p.exists() or p.stat().st_size == 0:
        return set()
    repair_tail(p)
    return set(read_table(p, RUNS_COLUMNS)["run_id"])


def _drop_orphan_progress(run_dir: Path, done: set[str]) -> None:
    """Remove progress rows of runs without a runs.csv row (killed between the two appends)."""
    p = Path(run_dir) / "progress.csv"
    if not p.exists() or p.stat().st_size == 0:
        return
    prog = read_table(p, PROGRESS_COLUMNS)
    keep = prog["run_id"].isin(done)
    if not keep.all():
        write_table(p, PROGRESS_COLUMNS, prog[keep])


def default_out_dir(suite: Suite) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("results") / "runs" / f"{stamp}-{suite.name}"


def prepare_dir(run_dir: Path, suite: Suite, resume: bool, force: bool, n_runs: int) -> None:
    """Check that ``run_dir`` may receive this suite's rows (refuse a different suite); clear it on --force."""
    meta = read_meta(run_dir) if run_dir.exists() else None
    has_rows = (run_dir / "runs.csv").exists()
    if resume:
        if meta is None:
            raise LiftbenchError(f"--resume {run_dir}: not a liftbench run directory (no meta.json)")
        if meta.get("suite_identity") != suite.identity():
            raise LiftbenchError(f"--resume {run_dir}: the directory holds a run of another suite "
                                 f"({meta.get('suite', {}).get('name')!r} with other settings or scenarios); "
                                 "resume it without suite arguments, or use another --out")
        return
    if meta is not None or has_rows:
        if force:
            for name in RUN_FILES:
                with contextlib.suppress(FileNotFoundError):
                    (run_dir / name).unlink()
            for name in RUN_DIRS:
                shutil.rmtree(run_dir / name, ignore_errors=True)
            return
        if meta is not None and meta.get("suite_identity") == suite.identity():
            n_done = len(done_run_ids(run_dir))
            raise LiftbenchError(f"{run_dir} already holds a run of this suite ({n_done}/{n_runs} runs done); "
                                 f"use --resume {run_dir} to finish it, or --force to start over")
        name = (meta or {}).get("suite", {}).get("name", "?")
        raise LiftbenchError(f"{run_dir} holds a run of a different suite ({name!r}); choose another --out, "
                             "or --force to replace it")


class RunWriter:
    """Appends each finished run to the run directory (npz, then progress rows, then the runs.csv row)."""

    def __init__(self, run_dir: Path) -> None:
        self.dir = Path(run_dir)
        (self.dir / "paths").mkdir(parents=True, exist_ok=True)
        for name in ("runs.csv", "progress.csv"):
            repair_tail(self.dir / name)

    def write(self, result: dict[str, Any]) -> None:
        row = result["row"]
        rid = row["run_id"]
        if result.get("arrays"):
            tmp = self.dir / "paths" / f"{rid}.tmp.npz"
            np.savez_compressed(tmp, **result["arrays"])
            os.replace(tmp, self.dir / "paths" / f"{rid}.npz")
        if result.get("progress"):
            append_rows(self.dir / "progress.csv", PROGRESS_COLUMNS,
                        [{"run_id": rid, "time_s": t, "best_cost": c} for t, c in result["progress"]])
        append_rows(self.dir / "runs.csv", RUNS_COLUMNS, [row])


def finalize(run_dir: Path, runs: list[RunSpec], optima: bool = True) -> None:
    """All runs done: fill optimality_gap, rewrite runs.csv / progress.csv in suite order, estimate the
    continuous optimum of every problem (``optima.csv``), write the summary."""
    from benchmarks.report.summary import fill_optimality_gap, load_run, summary_table, write_summary_md
    from benchmarks.tables import SUMMARY_COLUMNS

    run_dir = Path(run_dir)
    order = {r.run_id: r.index for r in runs}
    df = read_table(run_dir / "runs.csv", RUNS_COLUMNS)
    df = df[df["run_id"].isin(order)].drop_duplicates("run_id", keep="last").copy()
    df["run_index"] = df["run_id"].map(order).astype("Int64")
    df = df.sort_values("run_index", kind="stable").reset_index(drop=True)
    df = fill_optimality_gap(df)
    write_table(run_dir / "runs.csv", RUNS_COLUMNS, df)
    prog_path = run_dir / "progress.csv"
    if prog_path.exists():
        prog = read_table(prog_path, PROGRESS_COLUMNS)
        prog = prog[prog["run_id"].isin(set(df["run_id"]))].copy()
        prog["_order"] = prog["run_id"].map(order)
        prog = prog.sort_values(["_order", "time_s"], kind="stable")
        write_table(prog_path, PROGRESS_COLUMNS, prog)
    else:
        write_table(prog_path, PROGRESS_COLUMNS, [])
    from benchmarks.optimum import run_optima
    from benchmarks.report.families import write_family_report

    # once per problem, reused on resume; a suite with optima = false skips it (no continuous-optimum columns)
    table = run_optima(run_dir, runs, df) if optima else None
    write_table(run_dir / "summary.csv", SUMMARY_COLUMNS, summary_table(df, table))
    run = load_run(run_dir)
    write_summary_md(run_dir, run)
    write_family_report(run)  # statistics across problems, when the suite has families


# ====================================================================== progress display


class Progress:
    """tqdm bar on a terminal, one plain line per finished run otherwise."""

    def __init__(self, total: int, done: int, enabled: bool = True, stream: Any = None) -> None:
        self.total, self.done, self.failures = total, done, 0
        self.enabled = enabled
        self.stream = stream or sys.stdout
        self.t0 = time.monotonic()
        self.session_done = 0
        self.bar = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", file=self.stream, dynamic_ncols=True,
                            desc="runs", postfix={"failures": 0})

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.session_done += 1
        if row.get("status") not in SUCCESS_STATUSES:
            self.failures += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix(failures=self.failures, refresh=False)
            self.bar.update(1)
            return
        el = time.monotonic() - self.t0
        left = self.total - self.done
        eta = el / self.session_done * left if self.session_done else float("nan")
        t = row.get("time_s")
        ts = f"{t:.3g} s" if isinstance(t, float) and math.isfinite(t) else "-"
        sweep = row.get("sweep") or "{}"
        print(f"[{self.done}/{self.total}] {row['status']:<15} {row['label']} on {row['scenario']} seed {row['seed']}"
              + (f" {sweep}" if sweep != "{}" else "") + f"  {ts}  | elapsed {_hms(el)}  ETA {_hms(eta)}  "
              f"failures {self.failures}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = round(s)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


# ====================================================================== the public entry


def warmup_modules(suite: Suite) -> tuple[str, ...]:
    """Modules whose ``warmup()`` each worker calls once before its first run.

    ``planners.problem.motion`` (the certified motion check every plan and the evaluator use),
    ``planners.grid.lattice`` (kernel and lattice helpers) when the suite has a lattice planner, and
    the module of every planner in the suite (those that define a ``warmup()``). ``LIFTBENCH_WARMUP=0`` turns the
    warm-up off (the first run of each worker then pays for JIT compilation).
    """
    if os.environ.get(WARMUP_ENV, "").strip().lower() in ("0", "false", "no", "off"):
        return ()
    from planners.base import planner_class

    classes = [planner_class(e.planner) for e in suite.planners]
    mods = ["planners.problem.motion"]
    mods += ["planners.grid.lattice"] if any(c.needs_lattice for c in classes) else []
    mods += [c.__module__ for c in classes]
    return tuple(dict.fromkeys(mods))


def default_jobs() -> int:
    return os.cpu_count() or 1


def _warmup_summary(infos: list[dict[str, Any]]) -> dict[str, Any]:
    w = [float(i.get("warmup_s") or 0.0) for i in infos]
    imp = [float(i.get("import_s") or 0.0) for i in infos]
    return {"n_workers": len(infos), "jit_warmup_s_total": sum(w),
            "jit_warmup_s_mean": (sum(w) / len(w)) if w else None, "jit_warmup_s_max": max(w) if w else None,
            "import_s_mean": (sum(imp) / len(imp)) if imp else None}


def run_suite(suite: Suite, out_dir: Path | str | None = None, jobs: int | None = None, dask: str | None = None,
              resume: bool = False, force: bool = False, progress: bool = True) -> Path:
    """Run every missing run of ``suite`` into ``out_dir`` and write the final tables.

    Args:
        suite: a validated suite (:func:`benchmarks.suites.load_suite`).
        out_dir: run directory (default ``results/runs/<timestamp>-<suite>``).
        jobs: worker processes (default: cores); with ``dask="local"`` the LocalCluster size.
        dask: None (local workers), a scheduler address, or ``"local"``.
        resume: continue the run in ``out_dir`` (runs only the missing run ids).
        force: start over in a directory holding another run.
        progress: show the progress bar / lines.

    Returns:
        the run directory. Raises KeyboardInterrupt after recording an interrupted session.
    """
    runs = suite.expand()
    run_dir = Path(out_dir) if out_dir is not None else default_out_dir(suite)
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise LiftbenchError(f"--jobs must be at least 1, got {jobs}")
    prepare_dir(run_dir, suite, resume, force, len(runs))
    warmup = warmup_modules(suite)
    # connect to Dask before anything is written: an unreachable scheduler leaves no directory behind
    dask_executor = DaskExecutor(dask, jobs) if dask else None
    run_dir.mkdir(parents=True, exist_ok=True)
    writer = RunWriter(run_dir)
    done = done_run_ids(run_dir)
    _drop_orphan_progress(run_dir, done)
    pending = [r for r in runs if r.run_id not in done]

    from benchmarks.machine import machine_info

    meta = read_meta(run_dir) if resume else None
    session = {"start_time": utc_now(), "end_time": None, "jobs": jobs,
               "executor": f"dask:{dask}" if dask else "local", "host": socket.gethostname(),
               "runs_pending_at_start": len(pending), "runs_completed": 0, "status": "running",
               "command": sys.argv, "thread_env": {k: os.environ.get(k, v) for k, v in THREAD_ENV.items()},
               "plugins_env": os.environ.get(PLUGINS_ENV, "")}
    if meta is None:
        meta = {"meta_version": 1, "suite": suite.to_dict(), "suite_identity": suite.identity(),
                "n_runs": len(runs), "runs": [r.brief() for r in runs], "machine": machine_info(),
                "jobs": jobs, "executor": session["executor"], "start_time": session["start_time"],
                "end_time": None, "status": "running", "sessions": []}
    for old in meta["sessions"]:
        if old.get("status") == "running":  # that runner was killed
            old["status"] = "killed"
    meta["sessions"].append(session)
    meta["status"] = "running"
    _write_json_atomic(run_dir / "meta.json", meta)

    session["jit_warmup_modules"] = list(warmup)
    bar = Progress(len(runs), len(done), enabled=progress)
    executor: WorkerPool | DaskExecutor
    if dask_executor is not None:
        executor = dask_executor
    else:
        executor = WorkerPool(min(jobs, max(1, len(pending))), run_dir / "logs", plugins=suite.plugins,
                              warmup=warmup)
    status = "interrupted"
    prev_term = None
    if threading.current_thread() is threading.main_thread():  # `kill` ends the run like Ctrl-C does
        prev_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        for result in executor.run(dict(r.task(), warmup=warmup) for r in pending):
            writer.write(result)
            session["runs_completed"] += 1
            bar.update(result["row"])
        status = "complete"
    finally:
        if prev_term is not None:
            signal.signal(signal.SIGTERM, prev_term)
        bar.close()
        executor.close()
        session["end_time"] = utc_now()
        session["status"] = status
        session["workers"] = list(executor.worker_infos)
        session.update(_warmup_summary(executor.worker_infos))
        meta["status"] = status
        meta["end_time"] = session["end_time"]
        all_workers = [w for s in meta["sessions"] for w in s.get("workers", [])]
        meta["jit_warmup"] = _warmup_summary(all_workers)
        meta["jobs"] = jobs
        _write_json_atomic(run_dir / "meta.json", meta)
        if status == "complete":
            finalize(run_dir, runs, suite.optima)
        else:
            print(f"liftbench run: interrupted; {len(done) + session['runs_completed']}/{len(runs)} runs are in "
                  f"{run_dir}; finish with: liftbench run --resume {run_dir}", file=sys.stderr)
    return run_dir


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _csv_list(s: str | None) -> list[str] | None:
    if s is None:
        return None
    items = [x.strip() for x in s.split(",") if x.strip()]
    if not items:
        raise LiftbenchError(f"expected a comma-separated list, got {s!r}")
    return items


def build_suite(args: argparse.Namespace) -> Suite:
    """The suite of a ``liftbench run`` command line (from ``--resume DIR``'s meta.json when resuming)."""
    overrides = {"scenarios": _csv_list(args.scenarios), "planners": _csv_list(args.planners),
                 "seeds": args.seeds, "time_limit_s": args.time_limit,
                 "max_iterations": getattr(args, "max_iterations", None)}
    if args.resume and args.suite is None:
        meta = read_meta(Path(args.resume))
        if meta is None:
            raise LiftbenchError(f"--resume {args.resume}: not a liftbench run directory (no meta.json)")
        suite = suite_from_meta(meta["suite"])
    else:
        suite = load_suite(args.suite or "default")
    if any(v is not None for v in overrides.values()):
        suite = with_overrides(suite, **overrides)
    return suite


def cmd_run(args: argparse.Namespace) -> int:
    """``liftbench run``: run a suite and print its summary."""
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise LiftbenchError("give either --out DIR or --resume DIR, not both")
    suite = build_suite(args)
    for s in suite.skipped:
        print(f"note: planner entry {s!r} skipped (planner not available)", file=sys.stderr)
    out = args.resume or args.out
    run_dir = run_suite(suite, out_dir=out, jobs=args.jobs, dask=args.dask, resume=bool(args.resume),
                        force=bool(getattr(args, "force", False)))
    from benchmarks.report.summary import format_summary, load_run

    print()
    run = load_run(run_dir)
    print(format_summary(run))
    from benchmarks.report.families import family_tables, format_family_summary, has_families

    fam = has_families(run.runs)
    if fam:
        print(format_family_summary(family_tables(run.runs)[0]))
    print(f"\nwrote {run_dir}/runs.csv, summary.csv, summary.md, progress.csv, paths/, meta.json"
          + (", family_summary.csv, family_summary.md, family_wins.csv" if fam else ""))
    return 0

"""The worker side of ``liftbench run``: what runs inside a worker process.

:func:`worker_main` is a worker's entry point (started by :class:`benchmarks.pool.WorkerPool`):
imports and JIT warm-up once (:func:`worker_startup`), then one task at a time through
:func:`execute_run`, which builds the problem and planner, plans under the memory limit
(timed), evaluates the plan and returns its ``runs.csv`` row, its arrays for ``paths/`` and
its progress rows. :func:`die_with_parent` makes a child process die with its parent
(also used by ``liftbench arena``'s server).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import faulthandler
import json
import math
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suites import load_plugins
from benchmarks.tables import METRIC_COLUMNS, PLANNER_STATS, RUNS_COLUMNS, canonical_json, to_jsonable

SUCCESS_STATUSES = ("exact", "approximate")
#: statuses the runner sets; ``invalid_path``: the planner said exact/approximate but the path it delivered
#: fails the certified check (the evaluator's ``valid`` is False; ``invalid_reason`` and the message say why)
RUNNER_STATUSES = ("error", "crashed", "memory_exceeded", "invalid_path")
INVALID_PATH = "invalid_path"


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")



def worker_main(fd: int) -> None:
    """Entry point of a worker process: warm up, then run tasks received on socket ``fd`` until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's business
    die_with_parent()
    faulthandler.enable()  # a segfault leaves its Python traceback in the worker log
    conn = Connection(fd)
    init = conn.recv()
    for p in init.get("sys_path", []):
        if p not in sys.path:
            sys.path.append(p)
    conn.send({"kind": "ready", **worker_startup(tuple(init.get("plugins", ())), tuple(init.get("warmup", ())))})
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            break
        if task is None:
            break
        result = execute_run(task, lambda msg: conn.send(msg))
        conn.send({"kind": "result", **result})
        if result.get("recycle"):
            break
    conn.close()


def die_with_parent(expected_parent: int | None = None) -> None:
    """Ask Linux to SIGKILL this process when the process (thread) that started it dies.

    ``expected_parent``: the parent's pid as the parent knew it (e.g. passed in the environment), so
    that a parent that died before this call is noticed too (this process then exits at once).
    """
    parent = os.getppid() if expected_parent is None else int(expected_parent)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: poll instead
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent:
        os._exit(1)


_die_with_parent = die_with_parent  # the name it had in benchmarks.runner


def worker_startup(plugins: tuple[str, ...] = (), warmup: tuple[str, ...] = ()) -> dict[str, Any]:
    """Import the planners and their backends, then call ``warmup()`` of each module named in ``warmup``.

    Returns the worker's host, pid and the seconds of each step.
    """
    t0 = time.perf_counter()
    import importlib

    from planners.base import available_planners

    load_plugins(plugins)
    available_planners()
    for mod in ("benchmarks.metrics", "ompl", "casadi", "toppra"):
        with contextlib.suppress(ImportError):
            importlib.import_module(mod)
    import_s = time.perf_counter() - t0
    info: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid(), "import_s": import_s,
                            "warmup": [], "warmup_s": 0.0, "warmup_error": None}
    t1 = time.perf_counter()
    for name in warmup:
        try:
            fn = getattr(importlib.import_module(name), "warmup", None)
            if callable(fn):
                fn()
                info["warmup"].append(f"{name}.warmup")
        except Exception as exc:  # the first run will pay for compilation; say so in meta.json
            info["warmup_error"] = f"{name}.warmup: {type(exc).__name__}: {exc}"
    info["warmup_s"] = time.perf_counter() - t1
    return info


def base_row(task: dict[str, Any]) -> dict[str, Any]:
    """The run-identifying fields of a row (the rest empty)."""
    row: dict[str, Any] = dict.fromkeys(RUNS_COLUMNS)
    row.update(run_id=task["run_id"], run_index=task["index"], suite=task["suite"], scenario=task["scenario"],
               family=task.get("family", ""),
               sweep=canonical_json(task["sweep"]), label=task["label"], planner=task["planner"],
               options=canonical_json(task["options"]), seed=task["seed"], time_limit_s=task["time_limit_s"],
               max_iterations=task.get("max_iterations"),
               message="", stats="{}", finished_at=None)
    return row


def _exc_message(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _reset_peak_rss() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # reset VmHWM to the current RSS (Linux >= 4.0)
        return True
    except OSError:
        return False


def _peak_rss_MB(reset_ok: bool) -> float:
    if reset_ok:
        try:
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # lifetime peak (KiB on Linux)


@contextlib.contextmanager
def _address_space_limit(limit_MB: float) -> Iterator[None]:
    """Lower the soft RLIMIT_AS to ``limit_MB`` for the block (0: no limit)."""
    if not limit_MB or limit_MB <= 0:
        yield
        return
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    new = int(limit_MB * 2**20)
    if hard != resource.RLIM_INFINITY:
        new = min(new, hard)
    resource.setrlimit(resource.RLIMIT_AS, (new, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def execute_run(task: dict[str, Any], send: Callable[[dict], None] | None = None) -> dict[str, Any]:
    """Run one task in this process: build the problem and planner, plan (timed), evaluate.

    Returns:
        {"row": runs.csv row, "arrays": npz arrays, "progress": [(t, cost)], "recycle": bool}
        ``send`` (if given) gets {"kind": "planned", ...} when planning ends, so the watchdog
        can switch from the planning deadline to the evaluation deadline.
    """
    from benchmarks.scenarios import apply_overrides, problem_from_dict
    from planners.base import Budget, get_planner

    row = base_row(task)
    out: dict[str, Any] = {"row": row, "arrays": {}, "progress": [], "recycle": False}

    def finish() -> dict[str, Any]:
        row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
        row["finished_at"] = utc_now()
        row["message"] = " | ".join(str(row.get("message") or "").splitlines())
        return out

    try:
        load_plugins(tuple(task.get("plugins", ())))
        src = task["scenario_source"]
        table = apply_overrides(task["scenario_raw"], task["scenario_overrides"], src)
        problem = problem_from_dict(table, src, default_name=task["scenario"])
        planner = get_planner(task["planner"], **task["options"])
        row["options"] = canonical_json(dataclasses.asdict(planner.options))
        max_it = task.get("max_iterations")
        budget = Budget(time_limit_s=float(task["time_limit_s"]), seed=int(task["seed"]),
                        max_iterations=None if max_it is None else int(max_it))
    except Exception as exc:
        row.update(status="error", message=f"set-up failed: {_exc_message(exc)}")
        return finish()

    err: BaseException | None = None
    plan = None
    reset_ok = _reset_peak_rss()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with _address_space_limit(float(task.get("memory_limit_MB") or 0)):
            plan = planner.plan(problem, budget)
    except Exception as exc:  # MemoryError included; handled below, with the limit lifted
        err = exc
    time_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    row.update(time_s=time_s, cpu_s=cpu_s, peak_rss_MB=_peak_rss_MB(reset_ok))
    if err is not None:
        if isinstance(err, MemoryError):
            row.update(status="memory_exceeded",
                       message=f"over the memory limit of {task.get('memory_limit_MB'):g} MB: {_exc_message(err)}")
            out["recycle"] = True  # a fresh worker for the next run
        else:
            row.update(status="error", message=_exc_message(err))
        return finish()
    if send is not None:
        send({"kind": "planned", "time_s": time_s, "cpu_s": cpu_s, "peak_rss_MB": row["peak_rss_MB"],
              "status": str(plan.status.value)})
    _plan_fields(row, out, plan)
    t1 = time.perf_counter()
    try:
        metrics = evaluate_plan(problem, plan)
    except Exception as exc:
        row["message"] = (f"planner returned {plan.status.value}"
                          + (f" ({plan.message})" if plan.message else "")
                          + f"; evaluate() failed: {_exc_message(exc)}")
        row["status"] = "error"
        metrics = {}
    row["eval_time_s"] = time.perf_counter() - t1
    if row["status"] in SUCCESS_STATUSES and metrics and metrics.get("invalid_reason"):
        # no invalid path counts as a success, whoever planned it
        row["message"] = (f"planner returned {row['status']} but its path is not certified valid: "
                          f"{metrics['invalid_reason']}" + (f" ({row['message']})" if row.get("message") else ""))
        row["status"] = INVALID_PATH
    for name, col in METRIC_COLUMNS.items():
        v = metrics.get(name)
        if col.dtype == "str" and v is not None and not isinstance(v, str):
            v = json.dumps(to_jsonable(v))
        row[name] = v
    row["optimality_gap"] = None  # filled by the runner once every run of the problem is done
    return finish()


def _plan_fields(row: dict[str, Any], out: dict[str, Any], plan: Any) -> None:
    row["status"] = str(plan.status.value)
    row["message"] = plan.message or ""
    row["planner_cost"] = float(plan.cost) if plan.cost is not None else None
    wp = None if plan.waypoints is None else np.asarray(plan.waypoints, dtype=float)
    row["n_waypoints"] = None if wp is None else len(wp)
    stats = dict(plan.stats or {})
    arrays: dict[str, np.ndarray] = {}
    for k, v in list(stats.items()):  # arrays (e.g. raw_waypoints) go to paths/, not into the table
        if (isinstance(v, np.ndarray) and v.size > 1) or (isinstance(v, list | tuple) and v
                                                         and isinstance(v[0], list | tuple | np.ndarray)):
            a = np.asarray(v)
            if a.dtype.kind in "biuf":
                arrays[f"stats_{k}"] = a.astype(float)
            stats[k] = f"<array {list(a.shape)}>"
    row["stats"] = canonical_json(stats)
    for name, col in PLANNER_STATS.items():
        v = stats.get(name)
        if isinstance(v, bool) or v is None:
            continue
        try:
            v = float(v)
        except (TypeError, ValueError):
            continue
        if col.dtype == "Int64":
            row[name] = int(v) if math.isfinite(v) and v == int(v) else None
        else:
            row[name] = v
    if wp is not None:
        arrays["waypoints"] = wp
    if plan.trajectory is not None:
        for k in ("times", "q", "qd", "qdd", "tau"):
            arrays[f"trajectory_{k}"] = np.asarray(getattr(plan.trajectory, k), dtype=float)
    out["arrays"] = arrays
    out["progress"] = [(float(t), float(c)) for t, c in (plan.progress or [])]


def evaluate_plan(problem: Any, plan: Any) -> dict[str, Any]:
    """The evaluator's metrics for a plan that has a path (empty dict when it has none)."""
    if plan.waypoints is None and plan.trajectory is None:
        return {}
    from benchmarks.metrics import evaluate

    return evaluate(problem, plan)

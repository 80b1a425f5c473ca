"""``liftbench run``: every run of a suite in an isolated worker process, rows on disk as they finish.

Process model. The runner keeps ``--jobs`` long-lived worker processes (fresh interpreters
started with ``subprocess``, talking to the runner over a socket pair), each running one run
at a time, and a watchdog in the runner:

- a worker imports the planners once when it starts and does the JIT warm-up
  (``planners.grid.lattice.warmup()`` when the suite has a lattice planner, and the
  ``warmup()`` of any suite planner's module that has one), measured apart and reported in
  ``meta.json``, so that no run's ``time_s`` pays for compilation (``LIFTBENCH_WARMUP=0``
  skips it);
- a run that is still going at ``time_limit_s + grace_s`` gets its worker killed (SIGKILL
  to the worker's process group) and becomes a ``timeout`` row; a worker that dies
  (segfault, ``os.abort()``) gives a ``crashed`` row with the signal and faulthandler's
  innermost frame (full dump in ``logs/worker-<k>.log``); a planner that raises gives an
  ``error`` row; a ``MemoryError`` under the address-space limit
  (``resource.setrlimit(RLIMIT_AS)`` to ``memory_limit_MB``, set only around the planning
  call) gives ``memory_exceeded``. A killed or dead worker is replaced; the others go on.
- Why long-lived workers and not a process per run: imports and JIT compilation cost
  seconds, which a fresh process would pay on every run. Why not a ``multiprocessing.Pool``:
  it cannot kill one hung task without losing the others, so the watchdog owns each worker
  process itself. Workers are plain subprocesses (not ``multiprocessing`` children) so that
  the same code also runs inside Dask workers, which are daemonic processes that may not
  have ``multiprocessing`` children. Workers ignore Ctrl-C (the runner handles it), run in
  their own session, and die with the runner (``PR_SET_PDEATHSIG``): a killed runner leaves
  no stray planner behind. Library thread pools get one thread per worker
  (``OMP_NUM_THREADS=1`` etc., unless set), so ``--jobs N`` uses N cores.

With ``--dask ADDRESS`` (or ``--dask local`` for a LocalCluster of ``--jobs`` workers) each
run is a Dask task that runs the same worker, with the same watchdog, in a subprocess of
the Dask worker (one long-lived subprocess per Dask worker thread); the rows are the same.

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
import collections
import contextlib
import dataclasses
import datetime as _dt
import faulthandler
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from benchmarks.suites import PLUGINS_ENV, RunSpec, Suite, load_plugins, load_suite, suite_from_meta, with_overrides
from benchmarks.tables import (
    METRIC_COLUMNS,
    PLANNER_STATS,
    PROGRESS_COLUMNS,
    RUNS_COLUMNS,
    append_rows,
    canonical_json,
    read_table,
    repair_tail,
    to_jsonable,
    write_table,
)

SUCCESS_STATUSES = ("exact", "approximate")
RUNNER_STATUSES = ("error", "crashed", "memory_exceeded")
STARTUP_TIMEOUT_S = 900.0  # imports + JIT warm-up of a worker on a slow, busy machine
MAX_STARTUP_FAILURES = 3
WARMUP_ENV = "LIFTBENCH_WARMUP"  # "0": no JIT warm-up in the workers
# libraries' thread pools: one thread per worker, so --jobs N uses N cores (set unless the user set them)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}
RUN_FILES = ("runs.csv", "progress.csv", "summary.csv", "summary.md", "meta.json")
RUN_DIRS = ("paths", "logs")


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ====================================================================== worker side


def worker_main(fd: int) -> None:
    """Entry point of a worker process: warm up, then run tasks received on socket ``fd`` until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's business
    _die_with_parent()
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


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when the process (thread) that started it dies."""
    parent = os.getppid()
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
        budget = Budget(time_limit_s=float(task["time_limit_s"]), seed=int(task["seed"]))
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


# ====================================================================== runner side: the watchdog pool


@dataclasses.dataclass
class _Worker:
    slot: int
    proc: subprocess.Popen
    conn: Connection
    log: Path
    log_offset: int
    started: float
    state: str = "starting"  # starting, idle, busy, dead
    phase: str = ""  # planning, evaluating
    task: dict[str, Any] | None = None
    deadline: float = math.inf
    planned: dict[str, Any] | None = None
    info: dict[str, Any] | None = None


def _signal_name(rc: int | None) -> str:
    if rc is None:
        return "unknown exit"
    if rc < 0:
        try:
            return f"signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"signal {-rc}"
    return f"exit code {rc}"


def _crash_summary(path: Path, offset: int = 0) -> str:
    """The gist of a dead worker's log since ``offset``: faulthandler's error line and innermost frame."""
    try:
        with open(path, "rb") as fh:
            fh.seek(offset)
            text = fh.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].startswith("Fatal Python error"):
            frame = next((ln for ln in lines[i + 1:] if ln.startswith("File ")), "")
            return (lines[i] + (f"; innermost frame: {frame}" if frame else ""))[:400]
    return " / ".join(ln[:200] for ln in lines[-2:])


class WorkerPool:
    """``n`` worker processes with a watchdog; :meth:`run` yields one result per task as they finish.

    Args:
        n: number of worker processes.
        log_dir: where each worker's stdout/stderr goes (``worker-<slot>.log``).
        plugins: planner plugin modules the workers import at start.
    """

    def __init__(self, n: int, log_dir: Path, plugins: tuple[str, ...] = (), warmup: tuple[str, ...] = ()) -> None:
        if n < 1:
            raise LiftbenchError(f"--jobs must be at least 1, got {n}")
        self.n = n
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.plugins = plugins
        self.warmup = warmup
        self.workers: list[_Worker | None] = [None] * n
        self.worker_infos: list[dict[str, Any]] = []
        self._startup_failures = 0
        self._spawned = 0

    # -- processes

    def _spawn(self, slot: int) -> _Worker:
        parent_sock, child_sock = socket.socketpair()
        self._spawned += 1
        log = self.log_dir / f"worker-{slot}.log"
        log_offset = log.stat().st_size if log.exists() else 0
        env = dict(os.environ)
        for k, v in THREAD_ENV.items():
            env.setdefault(k, v)
        with open(log, "ab") as fh:
            fh.write(f"--- worker {slot} started {utc_now()}\n".encode())
            fh.flush()
            proc = subprocess.Popen(
                [sys.executable, "-c", "import sys; from benchmarks.runner import worker_main; "
                                       "worker_main(int(sys.argv[1]))", str(child_sock.fileno())],
                pass_fds=(child_sock.fileno(),), stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                env=env, start_new_session=True,
            )
        child_sock.close()
        conn = Connection(parent_sock.detach())
        w = _Worker(slot=slot, proc=proc, conn=conn, log=log, log_offset=log_offset, started=time.monotonic(),
                    deadline=time.monotonic() + STARTUP_TIMEOUT_S)
        with contextlib.suppress(OSError):  # a worker that died at once shows as EOF in the loop
            conn.send({"sys_path": [p for p in sys.path if p], "plugins": list(self.plugins),
                       "warmup": list(self.warmup)})
        self.workers[slot] = w
        return w

    def _kill(self, w: _Worker) -> int | None:
        if w.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(w.proc.pid, signal.SIGKILL)
            with contextlib.suppress(ProcessLookupError):
                w.proc.kill()
        try:
            rc = w.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            rc = None
        with contextlib.suppress(OSError):
            w.conn.close()
        w.state = "dead"
        return rc

    def close(self) -> None:
        """Stop every worker (politely if idle, SIGKILL otherwise)."""
        for w in self.workers:
            if w is None or w.state == "dead":
                continue
            if w.state == "idle":
                with contextlib.suppress(OSError):
                    w.conn.send(None)
                try:
                    w.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    pass
            self._kill(w)
        self.workers = [None] * self.n

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- results for runs that never reported

    def _failure(self, w: _Worker, status: str, message: str) -> dict[str, Any]:
        assert w.task is not None
        row = base_row(w.task)
        row.update(status=status, message=message, worker=f"{socket.gethostname()}:{w.proc.pid}",
                   finished_at=utc_now())
        if w.planned:  # died or hung while evaluating: the planning figures are known
            row.update(time_s=w.planned["time_s"], cpu_s=w.planned["cpu_s"], peak_rss_MB=w.planned["peak_rss_MB"])
        return {"row": row, "arrays": {}, "progress": [], "worker": self._info(w)}

    def _info(self, w: _Worker) -> dict[str, Any]:
        return dict(w.info or {"host": socket.gethostname(), "pid": w.proc.pid})

    # -- the loop

    def run(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Run the tasks, at most ``n`` at a time; yield each result when it arrives."""
        pending = collections.deque(tasks)
        while True:
            # a worker for every pending task that no idle or starting worker will take
            for w in self.workers:
                if w is not None and w.state == "idle" and w.proc.poll() is not None:
                    self._kill(w)  # died while idle (e.g. its parent thread ended): not a run's fault
            avail = sum(1 for w in self.workers if w is not None and w.state in ("starting", "idle"))
            for slot in range(self.n):
                w = self.workers[slot]
                if (w is None or w.state == "dead") and len(pending) > avail:
                    self._spawn(slot)
                    avail += 1
            for w in self.workers:
                if w is not None and w.state == "idle" and pending:
                    task = pending.popleft()
                    try:
                        w.conn.send(task)
                    except OSError:
                        pending.appendleft(task)
                        self._kill(w)
                        continue
                    w.state, w.phase, w.task, w.planned = "busy", "planning", task, None
                    w.deadline = time.monotonic() + float(task["time_limit_s"]) + float(task["grace_s"])
            live = [w for w in self.workers if w is not None and w.state in ("starting", "busy")]
            if not live:
                if not pending:
                    return
                continue
            timeout = max(0.0, min(w.deadline for w in live) - time.monotonic())
            ready = wait([w.conn for w in live], timeout=min(timeout, 1.0))
            for w in live:
                if w.conn in ready:
                    yield from self._on_message(w)
            now = time.monotonic()
            for w in live:
                if w.state in ("starting", "busy") and now >= w.deadline:
                    yield from self._on_deadline(w)

    def _on_message(self, w: _Worker) -> Iterator[dict[str, Any]]:
        try:
            msg = w.conn.recv()
        except (EOFError, OSError):
            yield from self._on_death(w)
            return
        kind = msg.get("kind")
        if kind == "ready":
            w.info = {k: msg.get(k) for k in ("host", "pid", "import_s", "warmup", "warmup_s", "warmup_error")}
            self.worker_infos.append(dict(w.info))
            w.state, w.deadline = "idle", math.inf
            self._startup_failures = 0
        elif kind == "planned" and w.state == "busy":
            w.planned, w.phase = msg, "evaluating"
            assert w.task is not None
            w.deadline = time.monotonic() + float(w.task["eval_timeout_s"])
        elif kind == "result" and w.state == "busy":
            result = {k: msg[k] for k in ("row", "arrays", "progress")}
            result["worker"] = self._info(w)
            w.state, w.task, w.phase, w.deadline = "idle", None, "", math.inf
            if msg.get("recycle"):
                self._kill(w)
            yield result

    def _on_death(self, w: _Worker) -> Iterator[dict[str, Any]]:
        state, phase = w.state, w.phase
        rc = self._kill(w)
        how = _signal_name(rc)
        tail = _crash_summary(w.log, w.log_offset)
        if state == "starting":
            self._startup_failures += 1
            if self._startup_failures >= MAX_STARTUP_FAILURES:
                raise LiftbenchError(f"worker processes die while starting ({how}); last lines of {w.log}: {tail}")
            return
        if state == "busy":
            when = "while planning" if phase == "planning" else "in the evaluator"
            yield self._failure(w, "crashed", f"worker process died {when} ({how}); see logs/{w.log.name}"
                                + (f": {tail}" if tail else ""))

    def _on_deadline(self, w: _Worker) -> Iterator[dict[str, Any]]:
        state, phase, task = w.state, w.phase, w.task
        self._kill(w)
        if state == "starting":
            self._startup_failures += 1
            if self._startup_failures >= MAX_STARTUP_FAILURES:
                raise LiftbenchError(f"worker processes did not start within {STARTUP_TIMEOUT_S:g} s; see {w.log}")
            return
        assert task is not None
        if phase == "planning":
            yield self._failure(w, "timeout", f"killed: no result within time_limit_s {task['time_limit_s']:g} s "
                                              f"+ grace_s {task['grace_s']:g} s")
        else:
            yield self._failure(w, "error", f"killed: the evaluator took longer than eval_timeout_s "
                                            f"{task['eval_timeout_s']:g} s (planner returned "
                                            f"{(w.planned or {}).get('status')})")


# ====================================================================== Dask


_DASK_LOCAL = threading.local()


def dask_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task inside a Dask worker: the same worker process and watchdog as the local path.

    One long-lived worker subprocess per Dask worker thread (warm-up paid once).
    """
    pool = getattr(_DASK_LOCAL, "pool", None)
    if pool is None:
        log_dir = Path(tempfile.mkdtemp(prefix="liftbench-dask-"))
        pool = _DASK_LOCAL.pool = WorkerPool(1, log_dir, plugins=tuple(task.get("plugins", ())),
                                             warmup=tuple(task.get("warmup", ())))
    results = list(pool.run([task]))
    return results[0]


class DaskExecutor:
    """Send tasks to a Dask scheduler (``"local"``: start a LocalCluster of ``n_workers``)."""

    def __init__(self, address: str, n_workers: int) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise LiftbenchError("--dask needs the distributed package: pip install 'liftbench[dask]'") from exc
        self.address = address
        self.cluster = None
        if address == "local":
            import logging

            self.cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, scheduler_kwargs={"dashboard": False},
                                        silence_logs=logging.WARNING)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=30)
            except OSError as exc:
                raise LiftbenchError(f"--dask {address}: cannot reach the scheduler: {exc}") from exc
        self.worker_infos: list[dict[str, Any]] = []
        self._futures: list[Any] = []

    def run(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        from distributed import as_completed

        tasks = list(tasks)
        self._futures = [self.client.submit(dask_task, t, key=f"liftbench-{t['run_id']}-{time.time_ns()}",
                                            pure=False, retries=0) for t in tasks]
        by_key = {f.key: t for f, t in zip(self._futures, tasks, strict=True)}
        seen: set[tuple] = set()
        for fut in as_completed(self._futures):
            try:
                result = fut.result()
            except Exception as exc:  # the Dask worker itself failed
                row = base_row(by_key[fut.key])
                row.update(status="crashed", message=f"Dask task failed: {_exc_message(exc)}", finished_at=utc_now())
                result = {"row": row, "arrays": {}, "progress": [], "worker": {}}
            info = result.get("worker") or {}
            key = (info.get("host"), info.get("pid"))
            if info and key not in seen:
                seen.add(key)
                self.worker_infos.append(info)
            yield result

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.cancel(self._futures)
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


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


def finalize(run_dir: Path, runs: list[RunSpec]) -> None:
    """All runs done: fill optimality_gap, rewrite runs.csv / progress.csv in suite order, write the summary."""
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
    write_table(run_dir / "summary.csv", SUMMARY_COLUMNS, summary_table(df))
    run = load_run(run_dir)
    write_summary_md(run_dir, run)
    from benchmarks.report.families import write_family_report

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

    ``planners.grid.lattice`` (kernel and lattice helpers) when the suite has a lattice planner, and the module of every
    planner in the suite (those that define a ``warmup()``). ``LIFTBENCH_WARMUP=0`` turns the
    warm-up off (the first run of each worker then pays for JIT compilation).
    """
    if os.environ.get(WARMUP_ENV, "").strip().lower() in ("0", "false", "no", "off"):
        return ()
    from planners.base import planner_class

    classes = [planner_class(e.planner) for e in suite.planners]
    mods = ["planners.grid.lattice"] if any(c.needs_lattice for c in classes) else []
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
            finalize(run_dir, runs)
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
                 "seeds": args.seeds, "time_limit_s": args.time_limit}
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

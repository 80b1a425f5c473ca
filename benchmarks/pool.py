"""The runner's worker processes: a pool of long-lived workers with a watchdog, and the Dask executor.

Process model. The runner keeps ``--jobs`` long-lived worker processes (fresh interpreters
started with ``subprocess``, talking to the runner over a socket pair), each running one run
at a time (:func:`benchmarks.worker.worker_main`), and a watchdog in the runner
(:class:`WorkerPool`):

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
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from benchmarks.errors import LiftbenchError
from benchmarks.worker import _exc_message, base_row, utc_now

STARTUP_TIMEOUT_S = 900.0  # imports + JIT warm-up of a worker on a slow, busy machine
MAX_STARTUP_FAILURES = 3
# libraries' thread pools and liftbench's own (dynamics._kernels.THREADS_ENV: the lattice build, the two-ended
# searches and marches): one thread per worker, so --jobs N uses N cores (set unless the user set them)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1", "LIFTBENCH_THREADS": "1"}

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
                [sys.executable, "-c", "import sys; from benchmarks.worker import worker_main; "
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

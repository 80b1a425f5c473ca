"""Section ``suite`` of ``liftbench perf``: the wall time of ``liftbench run --jobs 2`` (the default
suite) in a child process; skipped with ``--quick``."""


from __future__ import annotations

import csv
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.perf.common import _fmt

SUITE_LIMIT_S = 3600.0
SUITE_JOBS = 2


def perf_suite(quick: bool = False) -> list[dict]:
    """Wall time of the default suite, ``liftbench run --jobs 2 --out <tmpdir>``, as a child process.

    Skipped (one row saying so) with ``--quick``: it takes minutes. Otherwise one row: the wall
    time, the exit code, the runs written, and the planners' share (sum of ``time_s`` +
    ``eval_time_s`` over runs per planner label, seconds of worker time, not wall time).
    """
    import tempfile

    base = {"section": "suite", "case": "liftbench run (default suite)", "jobs": SUITE_JOBS,
            "target_s": 300.0}
    if quick:
        return [{**base, "status": "skipped (--quick: the suite takes minutes)"}]
    with tempfile.TemporaryDirectory(prefix="liftbench-perf-suite-") as tmp:
        out_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "benchmarks.cli", "run", "--jobs", str(SUITE_JOBS), "--out", str(out_dir)]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=SUITE_LIMIT_S)
        except subprocess.TimeoutExpired:
            return [{**base, "status": f"not finished in {SUITE_LIMIT_S:g} s", "wall_time_s": SUITE_LIMIT_S}]
        wall = time.perf_counter() - t0
        row: dict[str, Any] = {**base, "status": "ok" if proc.returncode == 0 else f"exit {proc.returncode}",
                               "wall_time_s": wall, "returncode": proc.returncode}
        if proc.returncode != 0:
            row["stderr_tail"] = proc.stderr.strip()[-300:]
        runs = out_dir / "runs.csv"
        if runs.exists():
            with open(runs, newline="") as f:
                table = list(csv.DictReader(f))
            row["runs"] = len(table)
            per: dict[str, float] = {}
            for r in table:
                t = sum(float(r.get(k) or 0.0) for k in ("time_s", "eval_time_s"))
                per[r.get("label", "?")] = per.get(r.get("label", "?"), 0.0) + t
            row["worker_time_s"] = sum(per.values())
            row["worker_time_by_label_s"] = {k: round(v, 2) for k, v in sorted(per.items(), key=lambda kv: -kv[1])}
            row["overhead_s"] = wall - row["worker_time_s"] / SUITE_JOBS
    return [row]


def _format_suite(rows: list[dict]) -> str:
    lines = ["[suite] `liftbench run` (default suite) as a child process"]
    for r in rows:
        lines.append(f"  jobs {r.get('jobs')}: {r.get('status')}, wall {_fmt(r.get('wall_time_s'))} s "
                     f"(target < {_fmt(r.get('target_s'))} s), runs {_fmt(r.get('runs'))}, "
                     f"worker time {_fmt(r.get('worker_time_s'))} s")
        if r.get("worker_time_by_label_s"):
            lines.append("    worker s by planner: " + ", ".join(f"{k} {v:g}"
                                                                 for k, v in r["worker_time_by_label_s"].items()))
    return "\n".join(lines)

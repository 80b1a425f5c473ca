"""``liftbench perf --quick`` never writes over the committed results/perf.csv: a run directory by default,
``--out`` otherwise, and an explicit ``--out results/perf.csv`` with ``--quick`` is refused."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.errors import LiftbenchError
from benchmarks.perf.command import COMMITTED_PERF, perf_out_path

REPO = Path(__file__).resolve().parents[1]


def test_perf_out_path():
    assert perf_out_path(None, quick=False) == COMMITTED_PERF
    quick = perf_out_path(None, quick=True)
    assert quick.parts[:2] == ("results", "runs") and quick.parent.name.endswith("-perf-quick")
    assert perf_out_path("x/perf.csv", quick=True) == Path("x/perf.csv")
    one = perf_out_path(None, quick=False, what="dynamics")  # one section's rows never replace the whole table
    assert one.parts[:2] == ("results", "runs") and one.parent.name.endswith("-perf-dynamics")
    assert perf_out_path(None, quick=False, what="all") == COMMITTED_PERF
    for bad in ("results/perf.csv", "results/../results/perf.csv", "results/perf_scaling.png"):
        with pytest.raises(LiftbenchError, match=r"would replace the committed results/perf\.csv"):
            perf_out_path(bad, quick=True)


def _digest(p: Path) -> str | None:
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else None


def _git_status() -> str:
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=REPO, capture_output=True,
                          text=True, check=True).stdout


@pytest.mark.skipif(not (REPO / ".git").exists(), reason="needs the git checkout")
def test_perf_quick_leaves_git_status_and_the_committed_csv_alone():
    pytest.importorskip("pinocchio")
    before, committed = _git_status(), _digest(REPO / COMMITTED_PERF)
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "perf", "dynamics", "--quick"], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = re.search(r"^wrote (\S+)", proc.stdout, re.M)
    assert m, proc.stdout
    written = REPO / m.group(1)
    try:
        assert written.exists() and written.parent.parent == REPO / "results" / "runs"
        assert _digest(REPO / COMMITTED_PERF) == committed
        assert _git_status() == before
    finally:
        if written.parent.name.endswith("-perf-quick"):
            shutil.rmtree(written.parent, ignore_errors=True)


def test_perf_quick_over_the_committed_csv_is_refused_before_measuring(monkeypatch, capsys):
    from benchmarks.cli import main

    monkeypatch.chdir(REPO)
    committed = _digest(REPO / COMMITTED_PERF)
    assert main(["perf", "dynamics", "--quick", "--out", "results/perf.csv"]) == 2
    assert "would replace the committed" in capsys.readouterr().err
    assert _digest(REPO / COMMITTED_PERF) == committed


def test_interleaved_best_keeps_the_result_of_the_fastest_run(monkeypatch):
    """Figures read from a result (a plan's search time, its relaxations per second) must belong to the
    run whose time is reported: each function's result is that of its fastest run, not of its last."""
    import benchmarks.perf.grid as pg

    clock = iter([0.3, 5.0, 0.1, 4.0, 0.2, 6.0])  # f runs 1-3: 0.3, 0.1, 0.2 s; g: 5, 4, 6 s
    monkeypatch.setattr(pg, "_timed", lambda fn: (fn(), next(clock)))
    calls = {"f": 0, "g": 0}

    def counted(name):
        def fn():
            calls[name] += 1
            return calls[name]
        return fn

    (f_out, f_t), (g_out, g_t) = pg._interleaved_best([counted("f"), counted("g")], 3)
    assert (f_out, f_t) == (2, 0.1) and (g_out, g_t) == (2, 4.0)
    assert calls == {"f": 3, "g": 3}


def test_best_plan_in_child_reports_the_fastest_solve_and_the_largest_memory(monkeypatch):
    import benchmarks.perf.grid as pg

    runs = iter([{"status": "exact", "total_time_s": 9.1, "peak_rss_mb": 610.0, "build_time_s": 1.0},
                 {"status": "exact", "total_time_s": 6.5, "peak_rss_mb": 630.0, "build_time_s": 0.9},
                 {"status": "exact", "total_time_s": 7.0, "peak_rss_mb": 620.0, "build_time_s": 0.8}])
    monkeypatch.setattr(pg, "plan_in_child", lambda res_deg: next(runs))
    best = pg.best_plan_in_child(1.0, repeats=3)
    assert best["total_time_s"] == 6.5 and best["build_time_s"] == 0.9 and best["peak_rss_mb"] == 630.0
    assert best["solve_times_s"] == "[9.1, 6.5, 7.0]"
    monkeypatch.setattr(pg, "plan_in_child", lambda res_deg: {"status": "not finished in 1020 s"})
    assert pg.best_plan_in_child(1.0, repeats=2) == {"status": "not finished in 1020 s"}


def test_interleaved_best_runs_short_calls_until_their_minimum_time(monkeypatch):
    """Calls of milliseconds get more rounds (until each function has run min_time_s), calls of seconds
    the minimum number; at most max_rounds."""
    import benchmarks.perf.grid as pg

    monkeypatch.setattr(pg, "_timed", lambda fn: (fn(), fn.t))
    fast, slow = (lambda: None), (lambda: None)
    fast.t, slow.t = 0.01, 1.0
    counts = {"fast": 0, "slow": 0}

    def counter(fn, name):
        def wrapped():
            counts[name] += 1
        wrapped.t = fn.t
        return wrapped

    pg._interleaved_best([counter(fast, "fast")], 3, min_time_s=0.25)
    assert counts["fast"] == 25  # 25 x 0.01 s
    pg._interleaved_best([counter(slow, "slow")], 3, min_time_s=0.25)
    assert counts["slow"] == 3
    counts["fast"] = 0
    pg._interleaved_best([counter(fast, "fast")], 3, min_time_s=10.0, max_rounds=40)
    assert counts["fast"] == 40

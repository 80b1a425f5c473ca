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

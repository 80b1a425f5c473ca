"""``liftbench perf``: the grid section end to end, and the section machinery."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys

import pytest

from benchmarks import perf
from benchmarks.errors import LiftbenchError


def test_perf_grid_quick_json(tmp_path):
    out_csv = tmp_path / "perf.csv"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "perf", "grid", "--json", "--quick",
                           "--out", str(out_csv)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    rows = data["rows"]
    impl = {r["implementation"]: r for r in rows}
    assert {"liftbench-dijkstra", "scipy-shared", "scipy-dense", "networkx", "liftbench-astar",
            "liftbench-modified_dijkstra"} <= set(impl)
    ours = impl["liftbench-dijkstra"]
    assert all(r["section"] == "grid" and r["case"] == "thesis-lift@10deg" for r in rows)
    for key in ("total_time_s", "build_time_s", "solve_time_s", "peak_mb", "lattice_nodes", "edges", "expanded",
                "speedup_vs_scipy-shared", "speedup_vs_scipy-dense", "memory_ratio_vs_scipy-shared", "warmup_s"):
        assert ours[key] is not None, key
    assert ours["lattice_nodes"] == 19 * 31 * 31
    assert ours["edges"] == impl["scipy-shared"]["edges"] == impl["scipy-dense"]["edges"]
    # the identical lattice: every reference finds the same optimum
    for name in ("scipy-shared", "scipy-dense", "networkx"):
        assert impl[name]["cost_rel_diff"] < 1e-9, name
    assert impl["liftbench-astar"]["gap_to_dijkstra"] == pytest.approx(0.0, abs=1e-9)
    assert impl["liftbench-modified_dijkstra"]["expansion_ratio_vs_dijkstra"] > 1
    # the CSV holds the same rows
    with open(out_csv) as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    assert {"section", "case", "implementation", "total_time_s"} <= set(table[0])


def test_all_iterates_over_the_sections(monkeypatch, tmp_path, capsys):
    calls = []

    def fake_a(quick):
        calls.append(("a", quick))
        return [{"section": "a", "case": "x", "value": 1.0}]

    def fake_b(quick):
        calls.append(("b", quick))
        return [{"section": "b", "case": "y", "other": "z"}]

    monkeypatch.setattr(perf, "SECTIONS", {"a": "m:a", "b": "m:b", "gone": "no_such_module:f"})
    table = {"a": fake_a, "b": fake_b}

    def lookup(name):
        if name in table:
            return table[name]
        raise LiftbenchError(f"perf section {name!r} is not available")

    monkeypatch.setattr(perf, "section_function", lookup)
    out = tmp_path / "p.csv"
    args = argparse.Namespace(what="all", json=True, quick=True, out=str(out))
    assert perf.cmd_perf(args) == 0
    assert calls == [("a", True), ("b", True)]
    data = json.loads(capsys.readouterr().out)
    assert [r["section"] for r in data["rows"]] == ["a", "b"]
    assert "gone" in data["skipped"]
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["section", "case", "value", "other"]
    # a single unavailable section is an error, not a skip
    with pytest.raises(LiftbenchError):
        perf.cmd_perf(argparse.Namespace(what="gone", json=False, quick=True, out=None))


def test_unknown_section_is_a_clear_error():
    with pytest.raises(LiftbenchError, match="sections"):
        perf.section_function("nope")

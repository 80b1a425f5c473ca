"""``liftbench perf``: the grid section end to end, and the section machinery."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.errors import LiftbenchError
from benchmarks.perf import command, grid, suite, targets


@pytest.mark.slow  # the default suite must stay under 6 minutes on 2 cores
def test_perf_grid_quick_json(tmp_path):
    out_csv = tmp_path / "perf.csv"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "perf", "grid", "--json", "--quick",
                           "--out", str(out_csv)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    all_rows = data["rows"]
    rows = [r for r in all_rows if r["section"] == "grid"]
    check = [r for r in rows if r["case"].endswith(":lattice-check")]
    rows = [r for r in rows if r not in check]
    # the lattice build with the certified check against the old sampled one, on shelf
    assert {r["implementation"] for r in check} == {"lattice-certified", "lattice-sampled-reference"}
    assert all(r["case"] == "shelf@10deg:lattice-check" and r["ratio_certified_to_sampled"] > 0 for r in check)
    impl = {r["implementation"]: r for r in rows}
    assert {"liftbench-dijkstra", "scipy-shared", "scipy-dense", "networkx", "liftbench-astar",
            "liftbench-modified_dijkstra"} <= set(impl)
    ours = impl["liftbench-dijkstra"]
    # one resolution: no fitted exponent (it needs two), every row of that case
    assert all(r["case"] == "thesis-lift@10deg" for r in rows)
    for key in ("total_time_s", "build_time_s", "solve_time_s", "peak_mb", "lattice_nodes", "edges", "expanded",
                "speedup_vs_scipy-shared", "speedup_vs_scipy-dense", "memory_ratio_vs_scipy-shared", "warmup_s",
                "relaxations", "relaxations_per_s"):
        assert ours[key] is not None, key
    assert impl["scipy-shared"]["relaxations_per_s"] > 0
    # the grid's targets are listed, not judged: they need the 1, 2, 3 and 5 deg lattices
    targets = [r for r in all_rows if r["section"] == "targets"]
    assert len(targets) == 11 and all(t["met"] is None for t in targets)
    assert {"liftbench plan thesis-lift dijkstra @1deg: solve time (s)",
            "liftbench plan thesis-lift dijkstra @1deg: peak RSS of the process (MB)",
            "dijkstra edge relaxations per second @2deg (M/s)"} <= {t["case"] for t in targets}
    assert {r["section"] for r in all_rows} == {"grid", "targets"}
    # the scaling plot next to the CSV
    assert data["plot"] == str(tmp_path / "perf_scaling.png")
    assert (tmp_path / "perf_scaling.png").stat().st_size > 1000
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
    assert len(table) == len(all_rows)
    assert {"section", "case", "implementation", "total_time_s"} <= set(table[0])


def test_all_iterates_over_the_sections(monkeypatch, tmp_path, capsys):
    calls = []

    def fake_a(quick):
        calls.append(("a", quick))
        return [{"section": "a", "case": "x", "value": 1.0}]

    def fake_b(quick):
        calls.append(("b", quick))
        return [{"section": "b", "case": "y", "other": "z"}]

    monkeypatch.setattr(command, "SECTIONS", {"a": "m:a", "b": "m:b", "gone": "no_such_module:f"})
    table = {"a": fake_a, "b": fake_b}

    def lookup(name):
        if name in table:
            return table[name]
        raise LiftbenchError(f"perf section {name!r} is not available")

    monkeypatch.setattr(command, "section_function", lookup)
    out = tmp_path / "p.csv"
    args = argparse.Namespace(what="all", json=True, quick=True, out=str(out))
    assert command.cmd_perf(args) == 0
    assert calls == [("a", True), ("b", True)]
    data = json.loads(capsys.readouterr().out)
    assert [r["section"] for r in data["rows"]] == ["a", "b"]
    assert "gone" in data["skipped"]
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["section", "case", "value", "other"]
    # a single unavailable section is an error, not a skip
    with pytest.raises(LiftbenchError):
        command.cmd_perf(argparse.Namespace(what="gone", json=False, quick=True, out=None))


def test_unknown_section_is_a_clear_error():
    with pytest.raises(LiftbenchError, match="sections"):
        command.section_function("nope")


# ----------------------------------------------------------------------------- derived figures


def _grid_rows(times: dict[str, list[float]], nodes: list[int], res: list[float]) -> list[dict]:
    rows = []
    for i, (n, r) in enumerate(zip(nodes, res, strict=True)):
        for impl, t in times.items():
            row = {"section": "grid", "case": f"thesis-lift@{r:g}deg", "resolution_deg": r,
                   "implementation": impl, "total_time_s": t[i]}
            if impl == "liftbench-dijkstra":
                row["lattice_nodes"] = n
            rows.append(row)
    return rows


def test_scaling_fit_recovers_a_power_law_and_plots(tmp_path):
    nodes = [10**4, 10**5, 10**6]
    rows = _grid_rows({"liftbench-dijkstra": [2e-7 * n**1.1 for n in nodes],
                       "scipy-shared": [1e-6 * n**1.0 for n in nodes],
                       "networkx": [3e-5 * nodes[0] ** 1.2, None, None]}, nodes, [10.0, 5.0, 2.0])
    fits = {f["implementation"]: f for f in grid.scaling_fits(rows)}
    assert set(fits) == {"liftbench-dijkstra", "scipy-shared"}  # networkx: one point, no fit
    assert fits["liftbench-dijkstra"]["exponent"] == pytest.approx(1.1, abs=1e-9)
    assert fits["liftbench-dijkstra"]["coefficient_s"] == pytest.approx(2e-7, rel=1e-6)
    assert fits["scipy-shared"]["exponent"] == pytest.approx(1.0, abs=1e-9)
    assert fits["scipy-shared"]["resolutions_deg"] == [10.0, 5.0, 2.0]
    out = grid.plot_scaling(rows + list(fits.values()), tmp_path / "s.png")
    assert out == tmp_path / "s.png" and out.stat().st_size > 1000
    assert "fitted exponent" in command.format_rows(rows + list(fits.values()))
    assert command.scaling_plot_path(Path("results/perf.csv")) == Path("results/perf_scaling.png")


def test_targets_are_judged_on_the_rows():
    rows = [
        {"section": "grid", "case": "thesis-lift@2deg", "implementation": "liftbench-dijkstra",
         "speedup_vs_scipy-shared": 9.0, "speedup_vs_scipy-dense": 40.0, "memory_ratio_vs_scipy-shared": 0.2,
         "memory_ratio_vs_scipy-dense": 0.05, "total_time_s": 1.0, "peak_mb": 3.0, "relaxations_per_s": 6e7},
        {"section": "grid", "case": "thesis-lift@5deg", "implementation": "liftbench-dijkstra",
         "speedup_vs_networkx": 250.0},
        {"section": "grid", "case": "thesis-lift@1deg plan", "implementation": "liftbench plan (child process)",
         "status": "exact", "total_time_s": 7.0, "peak_rss_mb": 800.0},
        {"section": "grid", "case": "thesis-lift@3deg", "implementation": "liftbench-dijkstra-extended",
         "status": "exact", "time_ratio_vs_full": 2.5, "total_time_s": 1.0},
        {"section": "grid", "case": "thesis-lift@2deg", "implementation": "liftbench-modified_dijkstra",
         "expansion_ratio_vs_dijkstra": 8.0, "gap_to_dijkstra": 0.0},
        {"section": "dynamics", "case": "static_torques", "size": 1000, "ratio": 60.0},
        {"section": "dynamics", "case": "static_torques", "size": 10**6, "ratio": 45.0},
        {"section": "rrt", "case": "ompl-defaults:equal-time", "objective": "static", "ratio_vs_length": 0.6},
        {"section": "suite", "case": "x", "status": "ok", "wall_time_s": 250.0, "runs": 3},
        {"section": "grid", "case": "shelf@2deg:lattice-check", "implementation": "lattice-certified",
         "ratio_certified_to_sampled": 1.1, "build_time_s": 5.0},
        {"section": "rrt", "case": "shelf:motion-check", "objective": "static", "motion_check": "certified",
         "ratio_certified_to_sampled": 0.7},
        {"section": "rrt", "case": "thesis-lift:motion-check", "objective": "static", "motion_check": "certified",
         "ratio_certified_to_sampled": 1.2},
    ]
    t = {r["case"]: r for r in targets.perf_targets(rows)}
    assert all(r["section"] == "targets" for r in t.values())
    assert t["dijkstra end to end vs scipy-shared @2deg (strict)"]["met"] is True
    assert t["dijkstra end to end vs networkx @5deg"]["met"] is True
    assert t["dijkstra peak memory / scipy-shared @2deg (strict)"]["met"] is False
    assert t["dijkstra peak memory / scipy-dense @2deg"]["met"] is True
    md = t["modified_dijkstra expansions: dijkstra / modified @2deg"]
    assert md["met"] is False and "gap" in md["detail"]
    st = t["batched static_torques vs pinocchio gravity loop (worst batch)"]
    assert st["measured"] == 45.0 and st["met"] is False  # judged on the worst batch
    assert t["dijkstra edge relaxations per second @2deg (M/s)"]["measured"] == 60.0
    assert t["dijkstra edge relaxations per second @2deg (M/s)"]["met"] is False
    assert t["liftbench plan thesis-lift dijkstra @1deg: solve time (s)"]["met"] is True
    assert t["liftbench plan thesis-lift dijkstra @1deg: peak RSS of the process (MB)"]["met"] is False
    assert t["dijkstra extended stencil / full stencil time, same resolution"]["met"] is True
    assert t["RRT* torque / path-length iterations/s (ompl-defaults, equal-time)"]["met"] is True
    assert t["RRT* torque / path-length iterations/s (k_nearest=False, equal-time)"]["met"] is None
    assert t["default suite wall time, --jobs 2 (s)"]["met"] is True
    assert t["lattice build @2deg on shelf: certified / sampled check time"]["met"] is True
    assert t["RRT* iterations/s, certified / sampled motion check (shelf)"]["met"] is False
    assert t["RRT* iterations/s, certified / sampled motion check (thesis-lift)"]["met"] is True
    text = targets.format_targets(list(t.values()))
    assert "MISSED" in text and "not measured" in text
    table = targets.targets_markdown(rows + list(t.values()), "a test machine").splitlines()
    body = [line for line in table if line.startswith("| ") and not line.startswith("| target")]
    assert len(body) == len(t) and "a test machine" in table[0]  # one line per target, none for other rows
    assert sum("**missed**" in line for line in body) == sum(r["met"] is False for r in t.values())
    # targets only for the sections that ran
    assert {r["of_section"] for r in targets.perf_targets(rows[5:6])} == {"dynamics"}


# ----------------------------------------------------------------------------- the other sections, tiny sizes


def test_perf_suite_is_a_choice_and_skipped_when_quick():
    from benchmarks.cli import build_parser

    assert build_parser().parse_args(["perf", "suite"]).what == "suite"
    rows = suite.perf_suite(quick=True)
    assert len(rows) == 1 and rows[0]["status"].startswith("skipped")
    assert "suite" in command.SECTIONS and list(command.SECTIONS)[-1] == "suite"


def test_perf_dynamics_quick():
    pytest.importorskip("pinocchio")
    from benchmarks.perf.dynamics import format_dynamics, perf_dynamics

    rows = perf_dynamics(quick=True)
    assert {(r["case"], r["size"]) for r in rows} == {(c, s) for c in ("static_torques", "inverse_dynamics")
                                                       for s in (10**3, 10**4)}
    for r in rows:
        assert r["ours_per_s"] > 0 and r["reference_per_s"] > 0
        assert r["ratio"] == pytest.approx(r["ours_per_s"] / r["reference_per_s"])
    assert "computeGeneralizedGravity" in format_dynamics(rows)


def test_perf_rrt_quick():
    pytest.importorskip("ompl")
    from benchmarks.perf.rrt import format_rrt, perf_rrt

    rows = perf_rrt(quick=True)
    cases = {(r["case"], r["objective"]) for r in rows}
    for config in ("ompl-defaults", "k_nearest=False"):
        assert {(f"{config}:equal-time", o) for o in ("length", "python_length", "static")} <= cases
        assert {(f"{config}:equal-iterations", o) for o in ("length", "static")} <= cases
    checks = [r for r in rows if r["case"].endswith(":motion-check")]
    assert {(r["case"], r["motion_check"]) for r in checks} == {
        (f"{s}:motion-check", c) for s in ("shelf", "thesis-lift") for c in ("certified", "sampled_reference")}
    assert all(r["iterations_per_s"] > 0 and r["ratio_certified_to_sampled"] > 0 for r in checks)
    rows = [r for r in rows if r not in checks]
    for r in rows:
        if r["case"].endswith("equal-iterations"):
            assert r["iterations"] == 200  # stopped on the iteration cap
        if r["case"] != "motion-cost-call":
            assert r["iterations_per_s"] > 0 and r["ratio_vs_length"] > 0
            if r["objective"] == "length":
                assert r["ratio_vs_length"] == pytest.approx(1.0) and r["motion_cost_calls"] is None
            else:
                assert r["calls_per_iteration"] > 0
    calls = {r["objective"]: r for r in rows if r["case"] == "motion-cost-call"}
    assert {"length", "python_constant", "static"} <= set(calls)
    assert calls["length"]["slowdown_vs_cpp_length"] == pytest.approx(1.0)
    assert "ratio" in format_rrt(rows) and "certified / sampled" in format_rrt(rows + checks)


def test_perf_toppra_quick():
    from benchmarks.perf.toppra import QUICK_GRIDPOINTS, format_toppra, perf_toppra

    rows = perf_toppra(quick=True)
    assert [(r["gridpoints"], r["implementation"]) for r in rows] == [
        (n, impl) for n in QUICK_GRIDPOINTS for impl in ("liftbench", "toppra-stock")]
    for r in rows:
        assert r["time_s"] > 0 and r["duration_s"] > 0
        if r["implementation"] == "liftbench":
            assert r["status"] == "ok" and r["attempts"] >= 1
            assert r["max_overshoot"] <= 1e-4  # the dense check's tolerance
            assert r["speedup_vs_toppra_stock"] > 0
    # the same path, grid and limits: the durations agree to the overshoot back-off
    for n in QUICK_GRIDPOINTS:
        ours, stock = (r for r in rows if r["gridpoints"] == n)
        assert ours["duration_s"] == pytest.approx(stock["duration_s"], rel=0.1)
    assert "speedup" in format_toppra(rows)


def test_perf_collocation_quick():
    pytest.importorskip("casadi")
    from benchmarks.perf.collocation import format_collocation, perf_collocation

    rows = perf_collocation(quick=True)
    runs = {r["run"] for r in rows}
    assert {"cold, expand=on", "cold, expand=off"} <= runs
    for r in rows:
        assert r["N"] == 10 and r["iterations"] > 0
        for key in ("build_time_s", "solver_setup_time_s", "ipopt_time_s", "eval_share", "total_time_s"):
            assert r[key] >= 0, key
        assert 0 < r["eval_share"] <= 1
    on = next(r for r in rows if r["run"] == "cold, expand=on")
    assert on["expand_speedup_ipopt"] > 0 and on["expand_speedup_total"] > 0
    if "warm" in runs:
        assert next(r for r in rows if r["run"] == "warm")["warm_iteration_ratio"] > 0
    assert "eval %" in format_collocation(rows)


def test_a_failing_section_is_a_row_and_the_others_are_kept(monkeypatch, tmp_path, capsys):
    """`perf all`: a section that raises becomes a row of section "failures" naming it and the error; the rows
    of the sections before and after it are written; the exit code says so; progress goes to stderr."""

    def fine(quick):
        return [{"section": "a", "case": "x", "value": 2.0}]

    def broken(quick):
        raise RuntimeError("kernel exploded")

    def later(quick):
        return [{"section": "c", "case": "z", "value": 3.0}]

    monkeypatch.setattr(command, "SECTIONS", {"a": "m:a", "b": "m:b", "c": "m:c"})
    monkeypatch.setattr(command, "section_function", {"a": fine, "b": broken, "c": later}.__getitem__)
    out = tmp_path / "p.csv"
    rc = command.cmd_perf(argparse.Namespace(what="all", json=False, quick=True, out=str(out)))
    assert rc == 1
    captured = capsys.readouterr()
    assert "[perf] b FAILED" in captured.err and "[perf] c done" in captured.err
    assert "b failed" in captured.err
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert [r["section"] for r in rows[:3]] == ["a", command.FAILED_SECTION, "c"]
    assert rows[1]["case"] == "b" and "RuntimeError: kernel exploded" in rows[1]["status"]


def test_networkx_reference_is_the_fastest_of_its_child_runs(monkeypatch):
    """networkx's time is the best of ``repeats`` child processes (ours is a best of several too), and a child
    over the time limit makes it None ("not finished"): child outputs faked, three runs of 9, 4 and 7 s."""
    times = iter([(8.0, 1.0), (3.0, 1.0), (5.0, 2.0)])
    calls = []

    def fake_run(cmd, **kw):
        calls.append(kw["timeout"])
        b, s = next(times)
        return subprocess.CompletedProcess(cmd, 0, stdout=json.dumps({"cost": 1.0, "build_time_s": b,
                                                                      "solve_time_s": s}) + "\n", stderr="")

    monkeypatch.setattr(grid.subprocess, "run", fake_run)
    r = grid._networkx(5.0, "thesis-lift", 60.0, repeats=3)
    assert (r["build_time_s"], r["solve_time_s"]) == (3.0, 1.0) and calls == [60.0] * 3

    def too_slow(cmd, **kw):
        raise subprocess.TimeoutExpired(cmd, kw["timeout"])

    monkeypatch.setattr(grid.subprocess, "run", too_slow)
    assert grid._networkx(5.0, "thesis-lift", 60.0) is None

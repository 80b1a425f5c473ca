"""OMPL benchmark logs: OMPL's own parser makes SQLite of them without warnings, holding our values."""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from liftbench_tiny_run import liftbench, tiny_run

from benchmarks.report import ompl_log
from benchmarks.tables import read_table


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tiny_run(tmp_path_factory.getbasetemp() / "tiny-shared")


def _parser_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("ompl_benchmark_statistics")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ompl_benchmark_statistics")
    return [found] if found else [sys.executable, "-m", "ompl.ompl_benchmark_statistics"]


@pytest.fixture(scope="module")
def parsed(run_dir, tmp_path_factory):
    """The logs written by `liftbench report --ompl-log`, parsed by OMPL's console script."""
    out = tmp_path_factory.mktemp("ompl")
    liftbench("report", str(run_dir), "--ompl-log", str(out / "bench.log"), cwd=out)
    logs = sorted(out.glob("bench*.log"))
    proc = subprocess.run(
        [*_parser_cmd(), "-d", str(out / "bench.db"), *map(str, logs)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=out,
    )
    assert proc.returncode == 0, proc.stderr
    return out, logs, proc


def test_parser_accepts_the_logs_without_warnings(parsed):
    _, logs, proc = parsed
    assert [p.name for p in logs] == [
        "bench.01.two-link_payload_kg=0.log",
        "bench.02.two-link_payload_kg=2.log",
    ]
    assert proc.stderr.strip() == ""
    noise = [
        ln
        for ln in proc.stdout.splitlines()
        if ln.strip() and not ln.startswith(("Processing ", "Parsing data for "))
    ]
    assert noise == []
    assert proc.stdout.count("Processing ") == 2


def test_database_holds_our_values(parsed, run_dir):
    out, _, _ = parsed
    runs = read_table(run_dir / "runs.csv")
    con = sqlite3.connect(out / "bench.db")
    exps = dict(con.execute("SELECT name, payload_kg FROM experiments").fetchall())
    assert exps == {"two-link:payload_kg=0": 0.0, "two-link:payload_kg=2": 2.0}
    versions = {v for (v,) in con.execute("SELECT version FROM experiments")}
    assert len(versions) == 1 and next(iter(versions)).startswith("liftbench ")
    planners = {n for (n,) in con.execute("SELECT name FROM plannerConfigs")}
    assert planners == set(runs["label"])
    q = """SELECT e.name, p.name, r.seed, r.time, r.solved, r.status, r.static_cost, r.dynamic_cost,
                  r.min_duration, r.path_length, r.clearance, r.correct_solution
           FROM runs r JOIN experiments e ON r.experimentid = e.id
           JOIN plannerConfigs p ON r.plannerid = p.id"""
    db = {(e, p, s): rest for e, p, s, *rest in con.execute(q).fetchall()}
    assert len(db) == len(runs)
    enum = [d for (d,) in con.execute("SELECT description FROM enums WHERE name = 'status' ORDER BY value")]
    assert enum == list(ompl_log.STATUS_ENUM)
    for r in runs.itertuples():
        exp = f"two-link:payload_kg={json.loads(r.sweep)['payload_kg']}"
        t, solved, status, static, dyn, topp, length, clear, correct = db[(exp, r.label, r.seed)]
        assert t == pytest.approx(r.time_s, rel=1e-12)
        assert solved == (1 if r.status in ("exact", "approximate") else 0)
        assert enum[status] == r.status
        assert static == pytest.approx(r.static_cost, rel=1e-12)
        assert dyn == pytest.approx(r.dynamic_cost_N2m2s, rel=1e-12)
        assert topp == pytest.approx(r.min_duration_s, rel=1e-12)
        assert length == pytest.approx(r.joint_path_length_rad, rel=1e-12)
        assert clear is None and np.isinf(r.min_clearance_m)  # no obstacles: inf -> NULL
        assert correct == int(bool(r.valid))
    # the views Planner Arena needs exist and answer
    best = con.execute("SELECT plannerid, avg_solved FROM bestPlannerConfigs").fetchall()
    assert len(best) == len(planners) and all(a == 1.0 for _, a in best)


def test_progress_of_the_anytime_planner(parsed, run_dir):
    """Progress is sampled as OMPL does, at N regular times per run: the step function of progress.csv."""
    out, _, _ = parsed
    progress = read_table(run_dir / "progress.csv")
    runs = read_table(run_dir / "runs.csv")
    con = sqlite3.connect(out / "bench.db")
    rows = con.execute("""SELECT p.name, r.seed, e.name, g.time, g.best_cost FROM progress g
                          JOIN runs r ON g.runid = r.id JOIN plannerConfigs p ON r.plannerid = p.id
                          JOIN experiments e ON r.experimentid = e.id
                          ORDER BY e.name, r.seed, g.time""").fetchall()
    with_progress = runs[runs["run_id"].isin(set(progress["run_id"]))]
    assert set(with_progress["label"]) == {"detour", "anytime"}
    n = ompl_log.PROGRESS_SAMPLES
    assert len(rows) == n * len(with_progress)
    for r in with_progress.itertuples():
        exp = f"two-link:payload_kg={json.loads(r.sweep)['payload_kg']}"
        got = [(t, c) for p, s, e, t, c in rows if (p, s, e) == (r.label, r.seed, exp)]
        p = progress[progress["run_id"] == r.run_id]
        T = max(r.time_s, p["time_s"].max())
        assert [t for t, _ in got] == pytest.approx(list(T * np.arange(1, n + 1) / n), rel=1e-12)
        for t, c in got:  # independently: the lowest best_cost reported at or before t, NULL before any
            before = p[p["time_s"] <= t * (1 + 1e-12)]["best_cost"]
            assert (c is None) if before.empty else c == pytest.approx(before.min(), rel=1e-12)
        assert got[-1][1] == pytest.approx(p["best_cost"].min(), rel=1e-12)


def test_python_api_gives_the_same_database(run_dir, tmp_path):
    res = ompl_log.write_ompl_database(run_dir, tmp_path / "b.db")
    assert res.warnings == [] and len(res.logs) == 2
    con = sqlite3.connect(res.database)
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == len(read_table(run_dir / "runs.csv"))


def test_single_experiment_is_written_to_the_given_file(tmp_path):
    assert ompl_log.log_paths(tmp_path / "x.log", ["a"]) == [tmp_path / "x.log"]
    paths = ompl_log.log_paths(tmp_path / "x.log", ["s:payload_kg=1", "s:payload_kg=2"])
    assert [p.name for p in paths] == ["x.01.s_payload_kg=1.log", "x.02.s_payload_kg=2.log"]


def test_log_format_details():
    # booleans 1/0, +inf and nan -> the parser's NULL tokens, -inf never written, integers as integers
    assert ompl_log._fmt(True, "BOOLEAN") == "1" and ompl_log._fmt(False, "BOOLEAN") == "0"
    assert ompl_log._fmt(float("inf"), "REAL") == "inf" and ompl_log._fmt(float("nan"), "REAL") == "nan"
    assert ompl_log._fmt(float("-inf"), "REAL") == "" and ompl_log._fmt(None, "REAL") == ""
    assert ompl_log._fmt(7.0, "INTEGER") == "7" and ompl_log._fmt(0.1, "REAL") == "0.1"
    # progress: regular samples of the best cost so far (unsorted, repeated times and inf allowed)
    p = pd.DataFrame({"time_s": [0.2, 0.1, 0.2, 0.3], "best_cost": [5.0, float("inf"), 4.0, 6.0]})
    pairs = ompl_log.progress_samples(p, run_time_s=0.4, n=4)
    assert pairs == [(0.1, float("inf")), (0.2, 4.0), (0.30000000000000004, 4.0), (0.4, 4.0)]
    assert ompl_log._progress_line(pairs[:2]) == "0.1,inf,;0.2,4.0,;"
    assert ompl_log.progress_samples(p.iloc[:0], 1.0) == []


def test_experiments_split_by_scenario_sweep_and_shared_option_sweep():
    """A planner option every run of a scenario point has (resolution) is part of the experiment;
    one only some entries have goes into the planner's name, so Planner Arena keeps them apart."""

    def frame(rows):
        return pd.DataFrame(rows, columns=["scenario", "sweep", "label"])

    shared = frame(
        [
            ("s", json.dumps({"payload_kg": 0, "resolution_deg": r}), lab)
            for r in (5, 10)
            for lab in ("dijkstra", "astar")
        ]
    )
    exps = ompl_log.experiments(shared)
    assert [e.name for e in exps] == ["s:payload_kg=0,resolution_deg=5", "s:payload_kg=0,resolution_deg=10"]
    assert exps[0].properties == {"payload_kg": 0, "resolution_deg": 5}
    mixed = frame(
        [
            ("s", json.dumps({"resolution_deg": 5}), "dijkstra"),
            ("s", json.dumps({"resolution_deg": 10}), "dijkstra"),
            ("s", "{}", "rrtstar"),
        ]
    )
    exps = ompl_log.experiments(mixed)
    assert [e.name for e in exps] == ["s"] and len(exps[0].runs) == 3
    keys = [
        ompl_log._planner_key(lab, json.loads(sw), exps[0].properties)
        for lab, sw in zip(mixed["label"], mixed["sweep"], strict=True)
    ]
    assert keys == ["dijkstra [resolution_deg=5]", "dijkstra [resolution_deg=10]", "rrtstar"]

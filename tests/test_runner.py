"""``liftbench run`` / ``report`` end to end through the real CLI, in subprocesses.

Test-only planners come from tests/liftbench_test_planners.py, loaded as a plugin
(``plugins = [...]`` in the suite, or ``LIFTBENCH_PLUGINS``), so the runner's behaviour on
errors, crashes, hangs and memory exhaustion is tested without the real planners.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks.tables import (
    NONDETERMINISTIC_COLUMNS,
    PROGRESS_COLUMNS,
    RUNS_COLUMNS,
    SUMMARY_COLUMNS,
    read_table,
)

TESTS = Path(__file__).resolve().parent
PLUGIN = "liftbench_test_planners"
STATUSES = {"exact", "approximate", "failed", "timeout", "invalid_start", "invalid_goal", "error", "crashed",
            "memory_exceeded", "invalid_path"}


def cli(*args: str, cwd: Path, env: dict | None = None, timeout: float = 300, check: bool = True):
    exe = Path(sys.executable).with_name("liftbench")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "benchmarks.cli"]
    full_env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    full_env.pop("LIFTBENCH_PLUGINS", None)
    full_env.update(env or {})
    proc = subprocess.run([*cmd, *args], cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"liftbench {' '.join(args)} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def deterministic(df: pd.DataFrame, drop: tuple[str, ...] = ()) -> pd.DataFrame:
    cols = [c for c in df.columns if c not in NONDETERMINISTIC_COLUMNS and not c.startswith(drop)]
    return df[cols].reset_index(drop=True)


# ---------------------------------------------------------------- the tiny suite, once per module

TINY_PLANNERS = ('[[planners]]\nlabel = "dijkstra@15deg"\nplanner = "dijkstra"\noptions = { resolution_deg = 15 }\n'
                 '[[planners]]\nlabel = "detour"\nplanner = "test_detour"\n')

TINY = f"""
name = "tiny"
description = "two-link, two planners, two seeds"
scenarios = ["two-link"]
seeds = 2
time_limit_s = 20
plugins = ["{PLUGIN}"]
{TINY_PLANNERS}"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    (root / "tiny.toml").write_text(TINY)
    proc = cli("run", "tiny.toml", "--out", "out", "--jobs", "2", cwd=root)
    return root, root / "out", proc


def test_tiny_suite_tables(tiny):
    _, out, proc = tiny
    assert "tiny" in proc.stdout and "two-link" in proc.stdout  # the printed summary
    runs = read_table(out / "runs.csv")  # checks header, column order and dtypes
    assert list(runs.columns) == list(RUNS_COLUMNS)
    for name, col in RUNS_COLUMNS.items():
        assert str(runs[name].dtype) == col.dtype, name
    assert len(runs) == 4
    assert list(runs["run_index"]) == [0, 1, 2, 3]
    assert list(runs["seed"]) == [0, 1, 0, 1]
    assert set(runs["status"]) <= STATUSES
    assert (runs["status"] == "exact").all(), runs[["label", "status", "message"]]
    assert runs["valid"].all()
    assert (runs["time_s"] > 0).all() and (runs["cpu_s"] >= 0).all() and (runs["peak_rss_MB"] > 10).all()
    assert runs["static_cost"].notna().all() and runs["optimality_gap"].notna().all()
    assert runs["optimality_gap"].min() == pytest.approx(0.0, abs=1e-12) and (runs["optimality_gap"] >= 0).all()
    assert all(isinstance(json.loads(o), dict) for o in runs["options"])
    # the stochastic planner depends on its seed, the deterministic one does not
    first = runs[runs["label"] != "detour"]["static_cost"]
    det = runs[runs["label"] == "detour"]["static_cost"]
    assert first.iloc[0] == first.iloc[1] and det.iloc[0] != det.iloc[1]
    # paths/ and progress.csv
    for rid, n in zip(runs["run_id"], runs["n_waypoints"], strict=True):
        with np.load(out / "paths" / f"{rid}.npz") as z:
            assert z["waypoints"].shape == (n, 2)
    prog = read_table(out / "progress.csv")
    assert list(prog.columns) == list(PROGRESS_COLUMNS)
    assert set(prog["run_id"]) == set(runs[runs["label"] == "detour"]["run_id"])
    summary = read_table(out / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_COLUMNS) and len(summary) == 2
    assert list(summary["runs"]) == [2, 2] and list(summary["success_rate"]) == [1.0, 1.0]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "complete" and meta["n_runs"] == 4 and meta["jobs"] == 2
    for key in ("liftbench_version", "python", "cpu_model", "usable_cores", "ram_MB", "os", "packages"):
        assert key in meta["machine"], key
    assert meta["suite"]["name"] == "tiny" and len(meta["runs"]) == 4
    assert meta["start_time"] <= meta["end_time"]
    assert meta["jit_warmup"]["n_workers"] >= 1
    assert (out / "summary.md").read_text().startswith("# liftbench run `tiny`")


@pytest.mark.slow  # the default suite must stay under 6 minutes on 2 cores
def test_dask_local_cluster_gives_the_same_rows(tiny):
    root, out, _ = tiny
    cli("run", "tiny.toml", "--out", "dask-out", "--jobs", "2", "--dask", "local", cwd=root)
    a, b = read_table(out / "runs.csv"), read_table(root / "dask-out" / "runs.csv")
    pd.testing.assert_frame_equal(deterministic(a), deterministic(b))
    pd.testing.assert_frame_equal(read_table(out / "progress.csv")[["run_id"]],
                                  read_table(root / "dask-out" / "progress.csv")[["run_id"]])
    meta = json.loads((root / "dask-out" / "meta.json").read_text())
    assert meta["sessions"][-1]["executor"] == "dask:local"


def main_in_process(capsys, *args: str) -> tuple[int, str, str]:
    """The CLI's main() in this process (for commands that fail before any worker starts)."""
    from benchmarks.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_existing_directory_is_refused_and_report_works(tiny, capsys, monkeypatch):
    root, out, _ = tiny
    monkeypatch.chdir(root)
    code, _, err = main_in_process(capsys, "run", "tiny.toml", "--out", "out")
    assert code == 2 and "already holds a run of this suite (4/4 runs done)" in err and "--resume" in err
    (root / "other.toml").write_text(TINY.replace('name = "tiny"', 'name = "other"').replace("seeds = 2", "seeds = 1"))
    code, _, err = main_in_process(capsys, "run", "other.toml", "--out", "out")
    assert code == 2 and "different suite ('tiny')" in err and "--force" in err
    code, _, err = main_in_process(capsys, "run", "other.toml", "--resume", "out")
    assert code == 2 and "another suite" in err
    assert len(read_table(out / "runs.csv")) == 4  # nothing was touched
    (out / "summary.md").unlink()
    code, stdout, _ = main_in_process(capsys, "report", "out")
    assert code == 0 and "two-link" in stdout and (out / "summary.md").exists()
    code, stdout, _ = main_in_process(capsys, "report", "out", "--plots", "--ompl-log", "x.log")
    assert code in (0, 1)  # the hooks wrote their files, or said clearly that they are not available
    assert "plots are not available" in stdout or "wrote out/figures" in stdout
    assert "OMPL log export is not available" in stdout or (root / "x.log").exists()


# ---------------------------------------------------------------- failures become rows


def test_failing_planners_give_rows_and_the_suite_completes(tmp_path):
    (tmp_path / "fail.toml").write_text("""
name = "fail"
scenarios = ["two-link"]
time_limit_s = 1
grace_s = 1
memory_limit_MB = 3000
[[planners]]
planner = "test_raise"
[[planners]]
planner = "test_abort"
[[planners]]
planner = "test_hang"
[[planners]]
planner = "test_memory"
[[planners]]
planner = "test_straight"
""")
    # plugins via the environment this time
    cli("run", "fail.toml", "--out", "out", "--jobs", "2", cwd=tmp_path, env={"LIFTBENCH_PLUGINS": PLUGIN})
    runs = read_table(tmp_path / "out" / "runs.csv").set_index("label")
    assert runs.loc["test_raise", "status"] == "error"
    assert "RuntimeError: test planner failure on purpose" in runs.loc["test_raise", "message"]
    assert runs.loc["test_abort", "status"] == "crashed"
    assert "SIGABRT" in runs.loc["test_abort", "message"]
    assert runs.loc["test_hang", "status"] == "timeout"
    assert "grace_s 1 s" in runs.loc["test_hang", "message"]
    assert runs.loc["test_memory", "status"] == "memory_exceeded"
    assert "3000 MB" in runs.loc["test_memory", "message"]
    assert runs.loc["test_straight", "status"] == "exact" and runs.loc["test_straight", "valid"]
    summary = read_table(tmp_path / "out" / "summary.csv").set_index("label")
    assert summary.loc["test_abort", "statuses"] == '{"crashed":1}'
    assert json.loads((tmp_path / "out" / "meta.json").read_text())["status"] == "complete"


def test_a_colliding_path_is_an_invalid_path_not_a_success(tmp_path):
    """A plugin planner claims exact for a path through the shelf's board: status invalid_path, the
    reason in the row, and a footnote line in the terminal summary."""
    (tmp_path / "bad.toml").write_text(f"""
name = "bad"
scenarios = ["shelf"]
time_limit_s = 10
optima = false
plugins = ["{PLUGIN}"]
[[planners]]
planner = "test_colliding"
""")
    proc = cli("run", "bad.toml", "--out", "out", "--jobs", "1", cwd=tmp_path)
    runs = read_table(tmp_path / "out" / "runs.csv")
    row = runs.iloc[0]
    assert row["status"] == "invalid_path" and not row["valid"]
    assert "touches obstacle 1 (box)" in row["invalid_reason"] and "deg" in row["invalid_reason"]
    assert row["message"].startswith("planner returned exact but its path is not certified valid")
    summary = read_table(tmp_path / "out" / "summary.csv")
    assert summary["success_rate"].iloc[0] == 0.0
    assert summary["statuses"].iloc[0] == '{"invalid_path":1}'
    assert "not exact: invalid_path 1" in proc.stdout
    assert "invalid_path: test_colliding on shelf seed 0: segment" in proc.stdout
    assert "Runs that did not succeed" in (tmp_path / "out" / "summary.md").read_text()


# ---------------------------------------------------------------- kill and resume


SLOW = f"""
name = "slow"
scenarios = ["two-link"]
seeds = 2
time_limit_s = 10
plugins = ["{PLUGIN}"]
[[planners]]
label = "straight-slow"
planner = "test_straight"
options = {{ sleep_s = 0.3 }}
[[planners]]
planner = "test_detour"
[sweep]
payload_kg = [0, 3]
"""


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    (tmp_path / "slow.toml").write_text(SLOW)
    cli("run", "slow.toml", "--out", "whole", "--jobs", "2", cwd=tmp_path)

    exe = Path(sys.executable).with_name("liftbench")
    # the caller's PYTHONPATH kept (a worktree first), as cli() does, so both halves run the same code
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([str(exe), "run", "slow.toml", "--out", "cut", "--jobs", "2"], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs_csv = tmp_path / "cut" / "runs.csv"
    t0 = time.monotonic()
    try:
        while not (runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 4):  # header + 3 rows
            assert proc.poll() is None, "the runner finished before it could be killed"
            assert time.monotonic() - t0 < 120
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    n_cut = runs_csv.read_text().count("\n") - 1  # complete rows (a half-written one is cut on resume)
    assert 3 <= n_cut < 8
    assert json.loads((tmp_path / "cut" / "meta.json").read_text())["status"] == "running"

    proc = cli("run", "--resume", "cut", "--jobs", "2", cwd=tmp_path)
    assert f"[{n_cut + 1}/8]" in proc.stdout and f"[{n_cut}/8]" not in proc.stdout  # only the missing runs ran
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    pd.testing.assert_frame_equal(deterministic(read_table(whole / "runs.csv")),
                                  deterministic(read_table(cut / "runs.csv")))
    pd.testing.assert_frame_equal(read_table(whole / "progress.csv"), read_table(cut / "progress.csv"))
    pd.testing.assert_frame_equal(deterministic(read_table(whole / "summary.csv"), drop=("time_s", "peak_rss")),
                                  deterministic(read_table(cut / "summary.csv"), drop=("time_s", "peak_rss")))
    assert sorted(p.name for p in (whole / "paths").iterdir()) == sorted(p.name for p in (cut / "paths").iterdir())
    meta = json.loads((cut / "meta.json").read_text())
    assert meta["status"] == "complete" and [s["status"] for s in meta["sessions"]] == ["killed", "complete"]
    shutil.rmtree(whole)


# ---------------------------------------------------------------- bad input through the CLI


BAD_SUITES = [
    ("[[planners]]\nplanner = 'nope'\n", "field 'planners[0].planner': unknown planner 'nope'; available planners"),
    ("[[planners]]\nplanner = 'test_straight'\noptions = { n_pts = 2 }\n",
     "field 'planners[0].options': unknown option(s) n_pts for planner 'test_straight'; valid options: n_points"),
    ("[[planners]]\nplanner = 'test_straight'\n[sweep]\npayload = [1]\n",
     "field 'sweep.payload': neither a scenario field nor an option"),
    ("seeds = 'x'\n[[planners]]\nplanner = 'test_straight'\n", "field 'seeds': must be a positive integer"),
    ("bogus = 1\n", "field 'bogus': unknown key; valid keys: name"),
]


def test_bad_suite_file_through_the_cli_subprocess(tmp_path):
    text, expected = BAD_SUITES[1]
    (tmp_path / "bad.toml").write_text(f'scenarios = ["two-link"]\nplugins = ["{PLUGIN}"]\n' + text)
    proc = cli("run", "bad.toml", "--out", "out", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    assert "bad.toml" in proc.stderr and expected in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()  # nothing half-written


@pytest.mark.parametrize(("text", "expected"), BAD_SUITES)
def test_bad_suite_files(tmp_path, capsys, monkeypatch, text, expected):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text(f'scenarios = ["two-link"]\nplugins = ["{PLUGIN}"]\n' + text)
    code, _, err = main_in_process(capsys, "run", "bad.toml", "--out", "out")
    assert code == 2
    assert "bad.toml" in err and expected in err, err
    assert not (tmp_path / "out").exists()


def test_cli_overrides_unknown_names(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(TINY)
    code, _, err = main_in_process(capsys, "run", "s.toml", "--planners", "nope", "--out", "o")
    assert code == 2 and "'nope' is neither a label" in err and "available planners" in err
    code, _, err = main_in_process(capsys, "run", "s.toml", "--scenarios", "nowhere", "--out", "o")
    assert code == 2 and "shipped scenarios: " in err
    code, _, err = main_in_process(capsys, "run", "no-such-suite", "--out", "o")
    assert code == 2 and "unknown suite 'no-such-suite'; shipped suites: " in err
    assert not (tmp_path / "o").exists()

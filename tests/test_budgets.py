"""Iteration budgets: ``max_iterations`` in suites and on the command line, refused where it cannot be honoured,
labels that say the budget the run had, and seeded iteration-budget runs that repeat across processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import liftbench_test_planners  # noqa: F401  (registers the test planners)
import numpy as np
import pandas as pd
import pytest

from benchmarks.errors import SuiteError
from benchmarks.suites import load_suite, relabel, suite_from_dict, suite_from_meta, with_overrides
from benchmarks.tables import NONDETERMINISTIC_COLUMNS, read_table
from planners.base import available_planners, planner_class

TESTS = Path(__file__).resolve().parent
PLUGIN = "liftbench_test_planners"


def test_max_iterations_reaches_every_run_and_meta():
    s = suite_from_dict({"scenarios": ["two-link"], "max_iterations": 300, "planners": [
        {"planner": "dijkstra", "label": "d"}, {"planner": "dijkstra", "label": "e", "max_iterations": 7}]})
    assert [e.max_iterations for e in s.planners] == [300, 7]
    runs = s.expand()
    assert [r.max_iterations for r in runs] == [300, 7]
    assert runs[1].task()["max_iterations"] == 7
    back = suite_from_meta(json.loads(json.dumps(s.to_dict())))
    assert [e.max_iterations for e in back.planners] == [300, 7] and back.identity() == s.identity()


def test_a_suite_without_max_iterations_keeps_its_identity_fields():
    s = suite_from_dict({"scenarios": ["two-link"], "planners": [{"planner": "dijkstra"}]})
    assert "max_iterations" not in s.to_dict()["planners"][0]


@pytest.mark.parametrize("where", ["suite", "entry"])
def test_max_iterations_on_a_planner_that_cannot_honour_it_is_refused(where):
    assert not planner_class("test_straight").supports_max_iterations
    entry = {"planner": "test_straight"}
    raw = {"scenarios": ["two-link"], "plugins": [PLUGIN], "planners": [{"planner": "dijkstra"}, entry]}
    (raw if where == "suite" else entry)["max_iterations"] = 100
    field = "max_iterations" if where == "suite" else r"planners\[1\]\.max_iterations"
    with pytest.raises(SuiteError, match=rf"field '{field}': planner 'test_straight' cannot honour max_iterations"):
        suite_from_dict(raw, source="s.toml")


def test_max_iterations_override_refused_for_a_planner_that_cannot_honour_it():
    s = suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN],
                         "planners": [{"planner": "test_straight", "label": "straight"}]})
    with pytest.raises(SuiteError, match=r"--max-iterations: entry 'straight': planner 'test_straight' cannot"):
        with_overrides(s, max_iterations=10)


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", True])
def test_max_iterations_must_be_a_positive_integer(bad):
    with pytest.raises(SuiteError, match="field 'max_iterations': must be a positive integer"):
        suite_from_dict({"scenarios": ["two-link"], "max_iterations": bad, "planners": [{"planner": "dijkstra"}]})


def test_anytime_builtin_planners_honour_max_iterations():
    for name in available_planners():
        cls = planner_class(name)
        if cls.anytime and cls.__module__.startswith("planners."):
            assert cls.supports_max_iterations, name


@pytest.mark.parametrize(("label", "tl", "it", "want"), [
    ("rrtstar@5s", 3.0, None, "rrtstar@3s"),
    ("rrtstar@5s", 2.5, None, "rrtstar@2.5s"),
    ("informed_rrtstar@10s", None, 500, "informed_rrtstar@10s+500it"),
    ("rrtstar@2000it", None, 500, "rrtstar@500it"),
    ("rrtstar@60s+2000it", 3.0, 10, "rrtstar@3s+10it"),
    ("dijkstra@5deg", 3.0, 10, "dijkstra@5deg"),  # names no budget
    ("rrtconnect", 3.0, None, "rrtconnect"),
    ("astar@2deg-w2", 3.0, None, "astar@2deg-w2"),
])
def test_relabel(label, tl, it, want):
    assert relabel(label, tl, it) == want


def test_time_limit_override_rewrites_budget_labels():
    s = load_suite("reference")
    t = with_overrides(s, planners=["rrtstar@10s", "dijkstra@5deg"], time_limit_s=3)
    assert [e.label for e in t.planners] == ["rrtstar@3s", "dijkstra@5deg"]
    assert all(r.label in ("rrtstar@3s", "dijkstra@5deg") for r in t.expand())


def test_relabel_collision_is_refused():
    s = suite_from_dict({"scenarios": ["two-link"], "planners": [
        {"planner": "dijkstra", "label": "d@5s"}, {"planner": "dijkstra", "label": "d@10s"}]})
    with pytest.raises(SuiteError, match=r"'d@5s' and 'd@10s' both become 'd@3s'"):
        with_overrides(s, time_limit_s=3)


# ---------------------------------------------------------------- repeatability across processes

REPEAT = """
name = "repeat"
scenarios = ["two-link"]
seeds = 2
time_limit_s = 60
[[planners]]
label = "rrtstar@300it"
planner = "rrtstar"
max_iterations = 300
[[planners]]
label = "informed_rrtstar@300it"
planner = "informed_rrtstar"
max_iterations = 300
[[planners]]
label = "bitstar@40it"
planner = "bitstar"
max_iterations = 40
[[planners]]
label = "collocation@15it"
planner = "collocation"
options = { mode = "static", max_refinements = 0 }
max_iterations = 15
seeds = 1
"""


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    env.pop("LIFTBENCH_PLUGINS", None)
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, f"{args} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def repeated(tmp_path_factory):
    root = tmp_path_factory.mktemp("repeat")
    (root / "repeat.toml").write_text(REPEAT)
    _cli("run", "repeat.toml", "--out", "a", "--jobs", "1", cwd=root)
    _cli("run", "repeat.toml", "--out", "b", "--jobs", "2", cwd=root)
    return root


def _rows(run_dir: Path, label: str) -> pd.DataFrame:
    df = read_table(run_dir / "runs.csv")
    cols = [c for c in df.columns if c not in NONDETERMINISTIC_COLUMNS]
    return df[df["label"] == label][cols].reset_index(drop=True)


@pytest.mark.slow  # two `liftbench run` processes with their JIT warm-up (~20 s on 2 busy cores)
@pytest.mark.parametrize("label", [
    "rrtstar@300it", "informed_rrtstar@300it", "bitstar@40it",
    "collocation@15it",
])
def test_same_seed_and_iteration_budget_give_identical_rows(repeated, label):
    """Two processes (``--jobs 1`` and ``--jobs 2``): every deterministic column identical, paths included."""
    a, b = _rows(repeated / "a", label), _rows(repeated / "b", label)
    assert len(a) >= 1 and (a["max_iterations"].notna()).all()
    assert a["status"].isin(["exact", "approximate", "timeout"]).all(), a[["status", "message"]]
    pd.testing.assert_frame_equal(a, b)

    for rid in a["run_id"]:
        pa, pb = repeated / "a" / "paths" / f"{rid}.npz", repeated / "b" / "paths" / f"{rid}.npz"
        assert pa.exists() == pb.exists()
        if pa.exists():
            with np.load(pa) as za, np.load(pb) as zb:
                assert za.files == zb.files
                for k in za.files:
                    np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
    stats = [json.loads(s) for s in read_table(repeated / "a" / "runs.csv").query("label == @label")["stats"]]
    if label.startswith(("rrtstar", "informed", "bitstar")):
        assert all(s["stop_reason"] == "iterations" for s in stats), stats


# ---------------------------------------------------------------- the planners honour the cap


@pytest.mark.parametrize("name", ["dijkstra", "astar", "modified_dijkstra"])
def test_lattice_expansions_stop_at_max_iterations(name):
    from benchmarks.scenarios import load_scenario
    from planners.base import Budget, PlanStatus, get_planner

    problem = load_scenario("thesis-lift")
    planner = get_planner(name, resolution_deg=10)
    full = planner.plan(problem, Budget(time_limit_s=60))
    assert full.status is PlanStatus.EXACT and full.stats["expanded"] > 20
    capped = planner.plan(problem, Budget(time_limit_s=60, max_iterations=20))
    assert capped.status is PlanStatus.TIMEOUT and capped.waypoints is None
    assert "expansion limit" in capped.message
    ample = planner.plan(problem, Budget(time_limit_s=60, max_iterations=10 * full.stats["expanded"]))
    assert ample.status is PlanStatus.EXACT and ample.cost == full.cost


def test_ompl_stops_on_the_iteration_count():
    pytest.importorskip("ompl")
    from benchmarks.scenarios import load_scenario
    from planners.base import Budget, get_planner

    plan = get_planner("rrtstar").plan(load_scenario("two-link"), Budget(time_limit_s=60, seed=3, max_iterations=250))
    assert plan.stats["stop_reason"] == "iterations" and plan.stats["iterations"] == 250


def test_plan_command_takes_max_iterations(capsys):
    from benchmarks.cli import main

    assert main(["plan", "thesis-lift", "--planner", "dijkstra", "--set", "resolution_deg=10",
                 "--max-iterations", "20"]) == 1
    assert "timeout (expansion limit reached" in capsys.readouterr().out
    assert main(["plan", "two-link", "--planner", "test_straight", "--max-iterations", "20"]) == 2
    assert "planner 'test_straight' cannot honour max_iterations" in capsys.readouterr().err

"""Suites that name families: expansion, validation, meta.json, and an interrupted family run resumed.

The resume test kills the runner (SIGKILL) mid-run and compares the resumed run's tables
with an uninterrupted run's (the pattern of test_runner.py).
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

import pandas as pd
import pytest
from test_runner import cli, deterministic

from benchmarks.errors import SuiteError
from benchmarks.suites import suite_from_dict, suite_from_meta, with_overrides
from benchmarks.tables import FAMILY_SUMMARY_COLUMNS, FAMILY_WINS_COLUMNS, read_table

TESTS = Path(__file__).resolve().parent
TINY = TESTS / "families" / "tiny-2r.toml"
DIJKSTRA = {"label": "dijkstra@15deg", "planner": "dijkstra", "options": {"resolution_deg": 15}}


def suite(**kw):
    raw = {"name": "fs", "families": [{"family": str(TINY), "count": 3, "seed": 1}], "planners": [DIJKSTRA], **kw}
    return suite_from_dict(raw, source=str(TESTS / "s.toml"))


def test_family_suite_expands_to_named_generated_scenarios():
    s = suite(scenarios=["two-link"])
    assert s.scenarios == ("two-link", "tiny-2r/0000", "tiny-2r/0001", "tiny-2r/0002")
    runs = s.expand()
    assert [r.family for r in runs] == ["", "tiny-2r", "tiny-2r", "tiny-2r"]
    assert runs[1].scenario_raw["name"] == "tiny-2r/0000" and runs[1].scenario_source.endswith("tiny-2r.toml#0")
    rec = s.to_dict()["families"][0]
    assert (rec["family"], rec["label"], rec["count"], rec["seed"]) == ("tiny-2r", "tiny-2r", 3, 1)
    assert [p["name"] for p in rec["scenarios"]] == ["tiny-2r/0000", "tiny-2r/0001", "tiny-2r/0002"]
    assert rec["scenarios"][2]["payload_kg"] == runs[3].scenario_raw["arm"]["payload_kg"]
    json.dumps(s.to_dict())  # meta.json-ready
    # without `scenarios`, a family suite has only the generated ones; a label renames them
    s2 = suite_from_dict({"families": [{"family": str(TINY), "count": 2, "label": "t2"}], "planners": [DIJKSTRA]})
    assert s2.scenarios == ("t2/0000", "t2/0001")


def test_meta_rebuilds_the_same_suite_and_notices_an_edited_family(tmp_path):
    fam = tmp_path / "fam.toml"
    shutil.copy(TINY, fam)
    raw = {"families": [{"family": str(fam), "count": 2}], "planners": [DIJKSTRA]}
    s = suite_from_dict(raw)
    back = suite_from_meta(json.loads(json.dumps(s.to_dict())))
    assert back.identity() == s.identity()
    assert [r.task() for r in back.expand()] == [r.task() for r in s.expand()]
    fam.write_text(fam.read_text().replace("max = 3.0", "max = 3.5"))  # the payload range changes
    with pytest.raises(SuiteError, match="no longer gives the recorded scenario 'tiny-2r/0000'"):
        suite_from_meta(json.loads(json.dumps(s.to_dict())))


def test_entry_scenarios_and_overrides_accept_family_labels():
    s = suite(scenarios=["two-link"], planners=[DIJKSTRA, {"planner": "dijkstra", "label": "d10",
                                                           "options": {"resolution_deg": 10},
                                                           "scenarios": ["tiny-2r"]}])
    assert s.planners[1].scenarios == ("tiny-2r/0000", "tiny-2r/0001", "tiny-2r/0002")
    o = with_overrides(s, scenarios=["tiny-2r/0001", "two-link"])
    assert o.scenarios == ("tiny-2r/0001", "two-link")
    assert with_overrides(s, scenarios=["tiny-2r"]).scenarios == ("tiny-2r/0000", "tiny-2r/0001", "tiny-2r/0002")


@pytest.mark.parametrize(("entry", "field", "reason"), [
    ({"family": str(TINY)}, "families[0].count", "missing (required)"),
    ({"family": str(TINY), "count": 0}, "families[0].count", "must be a positive integer"),
    ({"family": str(TINY), "count": 1, "sede": 1}, "families[0].sede", "unknown key; valid keys: family"),
    ({"family": "nope", "count": 1}, "families[0]", "unknown family 'nope'; shipped families"),
])
def test_bad_family_entries(entry, field, reason):
    with pytest.raises(SuiteError) as e:
        suite_from_dict({"families": [entry], "planners": [DIJKSTRA]}, source="s.toml")
    assert "s.toml" in str(e.value) and f"field '{field}'" in str(e.value) and reason in str(e.value), str(e.value)
    with pytest.raises(SuiteError, match="appears twice; give the entry its own label"):
        suite_from_dict({"families": [{"family": str(TINY), "count": 1}, {"family": str(TINY), "count": 1,
                                                                         "seed": 2}], "planners": [DIJKSTRA]})


FAMILY_SUITE = f"""
name = "fam-resume"
families = [{{ family = "{TINY}", count = 10, seed = 0 }}]
time_limit_s = 20
[[planners]]
label = "dijkstra@15deg"
planner = "dijkstra"
options = {{ resolution_deg = 15 }}
"""


@pytest.mark.slow
def test_family_suite_killed_and_resumed_equals_an_uninterrupted_run(tmp_path):
    (tmp_path / "fam.toml").write_text(FAMILY_SUITE)
    whole_proc = cli("run", "fam.toml", "--out", "whole", "--jobs", "2", cwd=tmp_path)
    assert "family tiny-2r" in whole_proc.stdout and "time SGM s" in whole_proc.stdout  # the family table

    exe = Path(sys.executable).with_name("liftbench")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "benchmarks.cli"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([*cmd, "run", "fam.toml", "--out", "cut", "--jobs", "2"], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs_csv = tmp_path / "cut" / "runs.csv"
    t0 = time.monotonic()
    try:
        while not (runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 3):  # header + 2 rows
            assert proc.poll() is None, "the runner finished before it could be killed"
            assert time.monotonic() - t0 < 300
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    n_cut = runs_csv.read_text().count("\n") - 1
    assert 2 <= n_cut < 10
    cli("run", "--resume", "cut", "--jobs", "2", cwd=tmp_path)
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    a, b = read_table(whole / "runs.csv"), read_table(cut / "runs.csv")
    assert list(a["family"].unique()) == ["tiny-2r"] and len(a) == 10
    pd.testing.assert_frame_equal(deterministic(a), deterministic(b))
    timed = ("time_sgm_s", "time_sgm_ratio")
    fa = read_table(whole / "family_summary.csv", FAMILY_SUMMARY_COLUMNS).drop(columns=list(timed))
    fb = read_table(cut / "family_summary.csv", FAMILY_SUMMARY_COLUMNS).drop(columns=list(timed))
    pd.testing.assert_frame_equal(fa, fb)
    pd.testing.assert_frame_equal(read_table(whole / "family_wins.csv", FAMILY_WINS_COLUMNS),
                                  read_table(cut / "family_wins.csv", FAMILY_WINS_COLUMNS))
    ma, mb = (json.loads((d / "meta.json").read_text()) for d in (whole, cut))
    assert ma["suite"]["families"] == mb["suite"]["families"]
    assert [s["status"] for s in mb["sessions"]] == ["killed", "complete"]
    assert fa["successes"].iloc[0] == 10

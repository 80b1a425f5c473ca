"""Suite files (loading, validation messages, expansion), the statistics, the table declarations, the summary."""

from __future__ import annotations

import json
import math

import liftbench_test_planners  # noqa: F401  (registers the test planners)
import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from benchmarks.errors import SuiteError
from benchmarks.report.summary import fill_optimality_gap, summary_table
from benchmarks.stats import median_ci, median_ci_rank, wilson_interval
from benchmarks.suites import (
    list_suites,
    load_suite,
    make_run_id,
    suite_from_dict,
    with_overrides,
)
from benchmarks.tables import (
    RUNS_COLUMNS,
    SUMMARY_COLUMNS,
    TableError,
    append_rows,
    read_table,
    repair_tail,
    write_table,
)
from planners.base import PlannerError, planner_class

PLUGIN = "liftbench_test_planners"


def write_suite(tmp_path, text: str):
    p = tmp_path / "suite.toml"
    p.write_text(text)
    return p


GOOD = f"""
name = "t"
scenarios = ["two-link"]
plugins = ["{PLUGIN}"]
seeds = 2
[[planners]]
planner = "test_straight"
[[planners]]
label = "detour"
planner = "test_detour"
"""


# ---------------------------------------------------------------- loading and messages


def test_good_suite_loads_and_expands(tmp_path):
    s = load_suite(write_suite(tmp_path, GOOD))
    runs = s.expand()
    assert [(r.label, r.seed) for r in runs] == [("test_straight", 0), ("test_straight", 1), ("detour", 0),
                                                 ("detour", 1)]
    assert [r.index for r in runs] == [0, 1, 2, 3]
    assert len({r.run_id for r in runs}) == 4
    assert runs[0].run_id == make_run_id("two-link", "test_straight", 0, {})
    assert s.time_limit_s == 30.0 and s.grace_s == 10.0
    assert s.optima and "optima" not in s.to_dict()  # the default keeps older run directories' identity


def test_optima_switch(tmp_path):
    off = load_suite(write_suite(tmp_path, "optima = false\n" + GOOD))
    assert off.optima is False and off.to_dict()["optima"] is False
    assert off.identity() != load_suite(write_suite(tmp_path, GOOD)).identity()
    with pytest.raises(SuiteError, match="field 'optima': must be true or false"):
        load_suite(write_suite(tmp_path, "optima = 1\n" + GOOD))


@pytest.mark.parametrize(("text", "field", "hint"), [
    ('seedz = 2\n', "seedz", "valid keys: name, description"),
    ('[[planners]]\nplanner = "nope"\n', "planners[2].planner", "available planners: "),
    ('[[planners]]\nplanner = "test_straight"\nlabel = "x"\noptions = { n_pts = 3 }\n', "planners[2].options",
     "valid options: n_points, sleep_s, smooth"),
    ('[[planners]]\nplanner = "test_straight"\nlabel = "x"\noptions = { n_points = 1 }\n', "planners[2].options",
     "n_points must be >= 2"),
    ('[[planners]]\nplanner = "test_straight"\nlabel = "x"\ncolour = 1\n', "planners[2].colour", "valid keys: label"),
    ('[sweep]\npayload = [1, 2]\n', "sweep.payload", "arm.payload_kg"),
    ('[sweep]\npayload_kg = [1, -2]\n', "sweep.payload_kg", "must be >= 0"),
    ('[sweep]\npayload_kg = 3\n', "sweep.payload_kg", "non-empty list"),
    ('time_limit_s = "10"\n', "time_limit_s", "must be a number"),
    ('memory_limit_MB = -1\n', "memory_limit_MB", ">= 0"),
])
def test_malformed_suite_messages(tmp_path, text, field, hint):
    head, body = GOOD.split("[[planners]]", 1)
    path = write_suite(tmp_path, head + text + "[[planners]]" + body if text.startswith(("seedz", "time_", "memory"))
                       else GOOD + text)
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f"field '{field}'" in msg
    assert hint in msg


def test_wrong_type_seeds_and_unknown_scenario(tmp_path):
    with pytest.raises(SuiteError, match=r"field 'seeds': must be a positive integer"):
        load_suite(write_suite(tmp_path, GOOD.replace("seeds = 2", 'seeds = "two"')))
    with pytest.raises(SuiteError, match=r"field 'scenarios\[0\]'.*shipped scenarios: .*two-link"):
        load_suite(write_suite(tmp_path, GOOD.replace('["two-link"]', '["no-such-scenario"]')))
    with pytest.raises(SuiteError, match=r"not valid TOML"):
        load_suite(write_suite(tmp_path, GOOD + "[[planners\n"))
    with pytest.raises(SuiteError, match=r"unknown suite 'nope'; shipped suites: .*default"):
        load_suite("nope")


def test_duplicate_label_and_bad_plugin(tmp_path):
    with pytest.raises(SuiteError, match=r"planners\[1\].label.*used twice"):
        suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN],
                         "planners": [{"planner": "test_straight"}, {"planner": "test_straight"}]}, "f.toml")
    with pytest.raises(SuiteError, match=r"field 'plugins': plugin module 'no_such_module_xyz'"):
        suite_from_dict({"plugins": ["no_such_module_xyz"]}, "f.toml")


def test_optional_entry_is_skipped():
    s = suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN],
                         "planners": [{"planner": "test_straight"}, {"planner": "not-installed", "optional": True}]})
    assert [e.label for e in s.planners] == ["test_straight"]
    assert s.skipped == ("not-installed",)


# ---------------------------------------------------------------- sweeps


def test_sweep_product_scenario_and_option_fields():
    s = suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN], "seeds": 1,
                         "planners": [{"planner": "test_straight"}, {"planner": "test_detour"}],
                         "sweep": {"payload_kg": [0, 1, 2], "n_points": [3, 7]}})
    runs = s.expand()
    straight = [r for r in runs if r.label == "test_straight"]
    detour = [r for r in runs if r.label == "test_detour"]
    assert len(straight) == 6 and len(detour) == 3  # the option sweep applies only where the option exists
    assert {json.dumps(r.sweep, sort_keys=True) for r in detour} == {f'{{"payload_kg": {p}}}' for p in (0, 1, 2)}
    assert {(r.sweep["payload_kg"], r.options["n_points"]) for r in straight} == {(p, n) for p in (0, 1, 2)
                                                                                  for n in (3, 7)}
    assert all(r.scenario_overrides == {"payload_kg": r.sweep["payload_kg"]} for r in runs)
    assert len({r.run_id for r in runs}) == len(runs)
    # order: scenario point outermost, then entry, then option point, then seed
    assert [r.sweep["payload_kg"] for r in runs] == [0] * 3 + [1] * 3 + [2] * 3


def test_sweep_option_also_set_in_entry_is_refused():
    with pytest.raises(SuiteError, match=r"sweep.n_points.*also sets option 'n_points'"):
        suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN],
                         "planners": [{"planner": "test_straight", "options": {"n_points": 4}}],
                         "sweep": {"n_points": [3, 7]}})


def test_run_ids_are_stable_and_distinct():
    a = make_run_id("two-link", "dijkstra@5deg", 0, {"payload_kg": 5})
    assert a == make_run_id("two-link", "dijkstra@5deg", 0, {"payload_kg": 5})
    assert a != make_run_id("two-link", "dijkstra@5deg", 1, {"payload_kg": 5})
    assert a != make_run_id("two-link", "dijkstra@5deg", 0, {"payload_kg": 10})
    assert "/" not in a and "@" not in a


def test_cli_overrides():
    s = suite_from_dict({"scenarios": ["two-link"], "plugins": [PLUGIN], "seeds": 3, "time_limit_s": 9,
                         "planners": [{"planner": "test_straight", "label": "a"}, {"planner": "test_detour"}]})
    t = with_overrides(s, planners=["a", "test_raise"], seeds=2, time_limit_s=1.5,
                       scenarios=["two-link", "thesis-lift"])
    assert [e.label for e in t.planners] == ["a", "test_raise"]
    assert t.scenarios == ("two-link", "thesis-lift")
    assert all(e.seeds == (0, 1) and e.time_limit_s == 1.5 for e in t.planners)
    assert len(t.expand()) == 2 * 2 * 2
    assert t.identity() != s.identity()
    with pytest.raises(SuiteError, match=r"neither a label .* nor a planner; available planners"):
        with_overrides(s, planners=["nope"])


def test_shipped_suites_listed_and_valid():
    names = dict(list_suites())
    assert {"default", "reference", "payload-sweep", "resolution-sweep"} <= set(names)
    assert all(names.values())  # each has a description
    default = load_suite("default")  # its entries are optional: loads with whatever is installed
    assert set(default.scenarios) == {"two-link", "thesis-lift", "heavy-lift", "shelf"}
    for name in ("reference", "payload-sweep", "resolution-sweep"):
        try:
            s = load_suite(name)
        except SuiteError as exc:
            try:  # only acceptable reason: a planner of the brief is not installed yet
                for p in ("dijkstra", "astar", "modified_dijkstra", "rrtstar", "collocation"):
                    planner_class(p)
            except PlannerError:
                continue
            raise AssertionError(f"shipped suite {name} does not load: {exc}") from exc
        assert len(s.expand()) > 0


# ---------------------------------------------------------------- statistics


@pytest.mark.parametrize("n", [6, 7, 10, 25, 60])
def test_median_ci_matches_scipy_quantile_test(n):
    x = np.random.default_rng(n).lognormal(size=n)
    m = median_ci(x)
    ref = sps.quantile_test(x, q=np.median(x), p=0.5).confidence_interval(0.95)
    assert m.median == pytest.approx(np.median(x))
    assert (m.lo, m.hi) == pytest.approx((ref.low, ref.high))
    assert m.coverage >= 0.95


def test_median_ci_small_samples():
    assert median_ci_rank(5) is None and median_ci_rank(6) == 1 and median_ci_rank(10) == 2
    m = median_ci([3.0, 1.0, 2.0])
    assert m.median == 2.0 and math.isnan(m.lo) and math.isnan(m.hi)
    m = median_ci([4.0, 4.0])  # a deterministic planner
    assert (m.median, m.lo, m.hi) == (4.0, 4.0, 4.0)
    m = median_ci([np.nan, np.inf])
    assert m.n == 0 and math.isnan(m.median)


@pytest.mark.parametrize(("k", "n"), [(0, 5), (3, 10), (10, 10), (17, 40)])
def test_wilson_matches_scipy(k, n):
    ref = sps.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ref.low, ref.high), abs=1e-12)


# ---------------------------------------------------------------- tables


def _row(**kw):
    row = dict.fromkeys(RUNS_COLUMNS)
    row.update(run_id="r0", run_index=0, suite="s", scenario="two-link", sweep="{}", label="a", planner="p",
               options="{}", seed=0, time_limit_s=1.0, status="exact", message="line 1\nline 2", valid=True,
               static_cost=2.5, min_clearance_m=math.inf, peak_static_torque_Nm=[1.0, 2.0], n_waypoints=3,
               stats="{}", worker="h:1", finished_at="t")
    row.update(kw)
    return row


def test_table_round_trip_and_checks(tmp_path):
    p = tmp_path / "runs.csv"
    append_rows(p, RUNS_COLUMNS, [_row(), _row(run_id="r1", valid=None, static_cost=np.nan, seed=1)])
    df = read_table(p)
    assert list(df.columns) == list(RUNS_COLUMNS)
    for name, col in RUNS_COLUMNS.items():
        assert str(df[name].dtype) == col.dtype, name
    assert df["message"][0] == "line 1 | line 2"
    assert df["min_clearance_m"][0] == math.inf
    assert df["valid"][0] and pd.isna(df["valid"][1])
    assert json.loads(df["peak_static_torque_Nm"][0]) == [1.0, 2.0]
    write_table(tmp_path / "copy.csv", RUNS_COLUMNS, df)
    pd.testing.assert_frame_equal(read_table(tmp_path / "copy.csv", RUNS_COLUMNS), df)
    # a half-written last line is cut
    with open(p, "a") as fh:
        fh.write("r2,2,s,two-")
    assert repair_tail(p) and len(read_table(p)) == 2
    # a wrong header or value is refused, naming the file and column
    bad = tmp_path / "summary.csv"
    bad.write_text("scenario,label\nx,y\n")
    with pytest.raises(TableError, match=r"summary.csv: columns differ .*missing sweep"):
        read_table(bad)
    text = p.read_text().replace(",exact,", ",exact,", 1)
    lines = text.splitlines()
    lines[1] = lines[1].replace(",True,", ",maybe,", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(TableError, match=r"column 'valid' \(boolean\)"):
        read_table(p)


def test_summary_gaps_and_lattice_optimum():
    rows = []
    costs = {("dijkstra", 10): 110.0, ("dijkstra", 5): 105.0, ("rrt", None): 100.0, ("bad", None): 90.0}
    i = 0
    for (planner, res), cost in costs.items():
        for seed in range(2):
            opts = json.dumps({"resolution_deg": res}) if res else "{}"
            status = "failed" if planner == "bad" else "exact"
            rows.append(_row(run_id=f"r{i}", run_index=i, planner=planner, label=f"{planner}{res or ''}",
                             options=opts, seed=seed, status=status, static_cost=cost + seed, message=""))
            i += 1
    df = pd.DataFrame(rows).astype({k: c.dtype for k, c in RUNS_COLUMNS.items() if c.dtype != "str"})
    df = fill_optimality_gap(df)
    assert df["optimality_gap"].iloc[0] == pytest.approx(110 / 100 - 1)
    assert pd.isna(df["optimality_gap"].iloc[-1])  # a failed run has no gap (and does not set the best)
    s = summary_table(df)
    assert list(s.columns) == list(SUMMARY_COLUMNS)
    assert list(s["label"]) == ["dijkstra10", "dijkstra5", "rrt", "bad"]
    assert (s["best_static_cost"] == 100.0).all()
    assert (s["lattice_optimum_static_cost"] == 105.0).all()  # the finest resolution, not the cheapest run
    r = s.set_index("label")
    assert r.loc["rrt", "gap_to_lattice_optimum"] == pytest.approx(np.median([100 / 105, 101 / 105]) - 1)
    assert r.loc["dijkstra10", "gap_to_best"] == pytest.approx(np.median([110 / 100, 111 / 100]) - 1)
    assert r.loc["bad", "successes"] == 0 and r.loc["bad", "success_rate"] == 0.0
    assert json.loads(r.loc["bad", "statuses"]) == {"failed": 2}
    assert r.loc["rrt", "success_rate_ci_lo"] == pytest.approx(wilson_interval(2, 2)[0])

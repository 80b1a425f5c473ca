"""``liftbench compare``: verdicts on synthetic run directories built with known differences, and its
statistics against scipy (``mannwhitneyu``, ``fisher_exact``); a slow end-to-end check that a seeded suite run
twice compares ``same`` everywhere."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from benchmarks.cli import main
from benchmarks.report.compare import (
    COMPARE_COLUMNS,
    compare_runs,
    fisher_exact_p,
    mann_whitney,
    u_null_pmf,
)
from benchmarks.tables import RUNS_COLUMNS, read_table, write_table

TESTS = Path(__file__).resolve().parent


def _row(i: int, scenario: str, label: str, planner: str, seed: int, status: str = "exact",
         static_cost: float | None = None, dynamic: float | None = None) -> dict:
    row = dict.fromkeys(RUNS_COLUMNS)
    row.update(run_id=f"{scenario}.{label}.s{seed}", run_index=i, suite="synthetic", scenario=scenario, sweep="{}",
               label=label, planner=planner, options="{}", seed=seed, time_limit_s=10.0, status=status, message="",
               valid=status == "exact", static_cost=static_cost if status == "exact" else None,
               dynamic_cost_N2m2s=dynamic if status == "exact" else None, stats="{}", worker="", finished_at="")
    return row


SHIFT = 1.0  # static_cost of "shifted" in B = A's values + SHIFT (worse: lower is better)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("cmp")
    xa = rng.normal(10.0, 0.5, 30)
    da = rng.lognormal(3.0, 0.3, 30)
    perm = rng.permutation(30)
    a, b = [], []
    for s in range(30):  # stochastic planner: static cost shifted, dynamic cost the same sample (permuted)
        a.append(_row(len(a), "two-link", "shifted", "rrtstar", s, static_cost=xa[s], dynamic=da[s]))
        b.append(_row(len(b), "two-link", "shifted", "rrtstar", s, static_cost=xa[perm[s]] + SHIFT,
                      dynamic=da[perm[s]]))
    for s in range(20):  # success rate 20/20 -> 8/20, every success costs the same
        a.append(_row(len(a), "two-link", "dropped", "informed_rrtstar", s, static_cost=5.0, dynamic=1.0))
        b.append(_row(len(b), "two-link", "dropped", "informed_rrtstar", s,
                      status="exact" if s < 8 else "timeout", static_cost=5.0, dynamic=1.0))
    for s in range(2):  # deterministic planners: identical, and a constant that improved
        for side in (a, b):
            side.append(_row(len(side), "two-link", "dijkstra@5deg", "dijkstra", s, static_cost=7.25, dynamic=3.5))
        a.append(_row(len(a), "two-link", "astar@5deg", "astar", s, static_cost=6.0, dynamic=2.0))
        b.append(_row(len(b), "two-link", "astar@5deg", "astar", s, static_cost=5.5, dynamic=2.0))
        # the last bits of a deterministic value moved (another summation order): numerical noise, same
        a.append(_row(len(a), "two-link", "noise", "modified_dijkstra", s, static_cost=7.25, dynamic=3.5))
        b.append(_row(len(b), "two-link", "noise", "modified_dijkstra", s, static_cost=7.25 * (1 + 1e-13),
                      dynamic=3.5))
    a.append(_row(len(a), "two-link", "gone", "rrtconnect", 0, static_cost=9.0, dynamic=1.0))
    b.append(_row(len(b), "shelf", "dijkstra@5deg", "dijkstra", 0, static_cost=9.0, dynamic=1.0))
    for name, rows in (("a", a), ("b", b)):
        (root / name).mkdir()
        write_table(root / name / "runs.csv", RUNS_COLUMNS, rows)
    return root, xa


def _get(df: pd.DataFrame, label: str, quantity: str) -> pd.Series:
    sel = df[(df["label"] == label) & (df["quantity"] == quantity) & (df["scenario"] == "two-link")]
    assert len(sel) == 1, (label, quantity)
    return sel.iloc[0]


def test_verdicts_as_constructed(synthetic):
    root, xa = synthetic
    cmp = compare_runs(root / "a", root / "b", metrics=("static_cost", "dynamic_cost_N2m2s"))
    df = cmp.rows
    r = _get(df, "shifted", "static_cost")
    assert r["verdict"] == "worse" and r["direction"] == "lower"
    assert r["shift"] == pytest.approx(SHIFT, abs=1e-12)  # y = x + 1: the differences are 1 + (x_j - x_i)
    assert r["shift_ci_lo"] < SHIFT < r["shift_ci_hi"]
    assert r["change"] == pytest.approx(SHIFT, abs=1e-12)
    assert r["test"] == "mann_whitney_exact"
    assert r["p_value"] == pytest.approx(sps.mannwhitneyu(xa + SHIFT, xa, method="exact").pvalue, rel=1e-9)
    assert _get(df, "shifted", "dynamic_cost_N2m2s")["verdict"] == "same"
    assert _get(df, "shifted", "success_rate")["verdict"] == "same"

    d = _get(df, "dropped", "success_rate")
    assert d["verdict"] == "worse" and d["a"] == 1.0 and d["b"] == pytest.approx(0.4)
    assert d["p_value"] == pytest.approx(sps.fisher_exact([[20, 0], [8, 12]]).pvalue, rel=1e-12)
    kept = _get(df, "dropped", "static_cost")  # the 8 remaining successes cost what the 20 did
    assert kept["verdict"] == "same" and kept["n_a"] == 20 and kept["n_b"] == 8 and kept["p_value"] == 1.0

    assert set(df[(df["label"] == "dijkstra@5deg") & (df["scenario"] == "two-link")]["verdict"]) == {"same"}
    noise = _get(df, "noise", "static_cost")
    assert noise["verdict"] == "same" and noise["test"] == "identical" and "within a relative" in noise["note"]
    strict = compare_runs(root / "a", root / "b", metrics=("static_cost",), rtol=0.0).rows
    assert _get(strict, "noise", "static_cost")["verdict"] == "worse"  # no tolerance: a (tiny) change
    a = _get(df, "astar@5deg", "static_cost")
    assert a["verdict"] == "better" and a["test"] == "deterministic" and a["change"] == pytest.approx(-0.5)

    only = df[df["verdict"].str.startswith("only_in")]
    assert sorted(zip(only["scenario"], only["label"], only["verdict"], strict=True)) == [
        ("shelf", "dijkstra@5deg", "only_in_b"), ("two-link", "gone", "only_in_a")]
    groups = df.drop_duplicates(["scenario", "label"]).set_index(["scenario", "label"])["group_verdict"]
    assert groups[("two-link", "shifted")] == "worse" and groups[("two-link", "dropped")] == "worse"
    assert groups[("two-link", "astar@5deg")] == "better" and groups[("two-link", "dijkstra@5deg")] == "same"
    assert cmp.worse


def test_compare_cli_outputs_and_exit_code(synthetic, capsys):
    root, _ = synthetic
    csv, md = root / "cmp.csv", root / "cmp.md"
    code = main(["compare", str(root / "a"), str(root / "b"), "--metric", "static_cost", "--out", str(csv),
                 "--out", str(md), "--fail-on-worse"])
    out = capsys.readouterr().out
    assert code == 1
    assert "shifted" in out and "worse" in out and "only in A" in out and "static_cost [(N·m)^2·rad]" in out
    back = read_table(csv, COMPARE_COLUMNS)
    assert set(back["quantity"]) == {"success_rate", "static_cost", ""}
    assert md.read_text().startswith("# liftbench compare")
    assert main(["compare", str(root / "a"), str(root / "b"), "--metric", "static_cost"]) == 0  # no gate
    assert main(["compare", str(root / "a"), str(root / "a"), "--fail-on-worse"]) == 0  # a run against itself
    capsys.readouterr()
    assert main(["compare", str(root / "a"), str(root / "b"), "--metric", "nope"]) == 2
    assert "not a numeric column of runs.csv" in capsys.readouterr().err


def test_a_run_against_itself_is_same_everywhere(synthetic):
    root, _ = synthetic
    df = compare_runs(root / "a", root / "a").rows
    assert set(df["verdict"]) <= {"same", "n/a"} and (df["verdict"] == "same").any()


# ---------------------------------------------------------------- statistics against scipy


@pytest.mark.parametrize(("m", "n"), [(1, 1), (2, 3), (5, 7), (8, 8), (12, 9), (25, 30)])
def test_mann_whitney_exact_against_scipy(m, n):
    rng = np.random.default_rng(m * 100 + n)
    for _ in range(5):
        x, y = rng.normal(size=m), rng.normal(0.7, 1.3, size=n)
        mw = mann_whitney(x, y)
        ref = sps.mannwhitneyu(y, x, method="exact", alternative="two-sided")
        assert mw.method == "exact" and mw.u == ref.statistic
        assert mw.p_value == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-15)


def test_mann_whitney_with_ties_against_scipy_asymptotic():
    rng = np.random.default_rng(3)
    for m, n in ((6, 9), (20, 20), (40, 15)):
        x, y = rng.integers(0, 5, m).astype(float), rng.integers(1, 6, n).astype(float)
        mw = mann_whitney(x, y)
        ref = sps.mannwhitneyu(y, x, method="asymptotic", use_continuity=True, alternative="two-sided")
        assert mw.method == "normal" and mw.u == ref.statistic
        assert mw.p_value == pytest.approx(ref.pvalue, rel=1e-9)


def test_u_null_distribution_against_scipy():
    for m, n in ((3, 4), (7, 5), (10, 10)):
        pmf = u_null_pmf(m, n)
        assert pmf.sum() == pytest.approx(1.0, abs=1e-12)
        # scipy's exact two-sided p-value of an observed U equals 2 P(U >= max(u, mn - u))
        x = np.arange(m, dtype=float)
        for shift in (-3.5, 0.5, 2.25):
            y = np.arange(n, dtype=float) + shift
            u = float(((y[:, None] - x[None, :]) > 0).sum())
            big = int(max(u, m * n - u))
            assert min(1.0, 2 * pmf[big:].sum()) == pytest.approx(
                sps.mannwhitneyu(y, x, method="exact").pvalue, rel=1e-9)


@pytest.mark.parametrize("alpha", [0.05, 0.1])
def test_hodges_lehmann_interval_is_the_set_of_shifts_scipy_does_not_reject(alpha):
    """The interval [d_(k), d_(mn-k+1)] inverts the exact test: shifts just inside are not rejected by
    scipy's exact Mann-Whitney test at alpha, shifts just outside are."""
    rng = np.random.default_rng(11)
    for m, n in ((8, 10), (15, 12)):
        x, y = rng.normal(size=m), rng.normal(1.0, size=n)
        mw = mann_whitney(x, y, alpha)
        d = np.sort((y[:, None] - x[None, :]).ravel())
        assert mw.shift == pytest.approx(np.median(d))
        i_lo, i_hi = int(np.searchsorted(d, mw.lo)), int(np.searchsorted(d, mw.hi))
        inside = ((d[i_lo] + d[i_lo + 1]) / 2, (d[i_hi - 1] + d[i_hi]) / 2)
        outside = ((d[i_lo - 1] + d[i_lo]) / 2, (d[i_hi] + d[i_hi + 1]) / 2)
        for delta in inside:
            assert sps.mannwhitneyu(y - delta, x, method="exact").pvalue > alpha
        for delta in outside:
            assert sps.mannwhitneyu(y - delta, x, method="exact").pvalue <= alpha


def test_fisher_exact_against_scipy():
    rng = np.random.default_rng(5)
    cases = [(0, 0, 0, 0), (5, 5, 0, 5), (20, 20, 8, 20), (1, 3, 2, 2), (0, 7, 7, 7)]
    cases += [tuple(int(v) for v in (k1, n1, k2, n2)) for n1, n2 in rng.integers(1, 40, (20, 2))
              for k1, k2 in [(rng.integers(0, n1 + 1), rng.integers(0, n2 + 1))]]
    for k_a, n_a, k_b, n_b in cases:
        ref = 1.0 if n_a + n_b == 0 else sps.fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]]).pvalue
        assert fisher_exact_p(k_a, n_a, k_b, n_b) == pytest.approx(ref, rel=1e-9), (k_a, n_a, k_b, n_b)


# ---------------------------------------------------------------- end to end (slow)

TWICE = """
name = "twice"
scenarios = ["two-link", "thesis-lift"]
seeds = 3
time_limit_s = 60
[[planners]]
label = "dijkstra@10deg"
planner = "dijkstra"
options = { resolution_deg = 10 }
seeds = 1
[[planners]]
label = "rrtstar@300it"
planner = "rrtstar"
max_iterations = 300
[[planners]]
label = "bitstar@30it"
planner = "bitstar"
max_iterations = 30
"""


@pytest.mark.slow
def test_a_seeded_suite_run_twice_compares_same_everywhere(tmp_path):
    (tmp_path / "twice.toml").write_text(TWICE)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    for out in ("a", "b"):
        proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "run", "twice.toml", "--out", out,
                               "--jobs", "2"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "benchmarks.cli", "compare", "a", "b", "--fail-on-worse",
                           "--metric", "static_cost,dynamic_cost_N2m2s,joint_path_length_rad,n_waypoints",
                           "--out", "cmp.csv"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    df = read_table(tmp_path / "cmp.csv", COMPARE_COLUMNS)
    assert len(df) == 2 * 3 * 5 and set(df["verdict"]) == {"same"}, df[df["verdict"] != "same"]
    assert (df.loc[df["quantity"] != "success_rate", "test"] == "identical").all()


def test_a_run_of_another_version_compares(synthetic, tmp_path):
    """runs.csv with a column fewer and one more (an older or newer liftbench) still compares; a missing
    needed column is named."""
    root, _ = synthetic
    raw = pd.read_csv(root / "a" / "runs.csv", dtype=str, keep_default_na=False)
    other = tmp_path / "old"
    other.mkdir()
    raw.drop(columns=["max_iterations", "eval_time_s"]).assign(future_metric="1").to_csv(other / "runs.csv",
                                                                                       index=False)
    pd.testing.assert_frame_equal(compare_runs(root / "a", other).rows, compare_runs(root / "a", root / "a").rows)
    raw.drop(columns=["static_cost"]).to_csv(other / "runs.csv", index=False)
    from benchmarks.tables import TableError

    with pytest.raises(TableError, match=r"old/runs\.csv: lacks column\(s\) static_cost"):
        compare_runs(root / "a", other)

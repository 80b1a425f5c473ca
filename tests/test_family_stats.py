"""Statistics across problems against values computed by hand on small tables.

The tables include ties, failures (inf), a run that did not happen (NaN) and a planner
that never succeeds; each expected number is derived in the comment next to it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from benchmarks.report.families import COST_FAILURE_PENALTY, TIME_SHIFT_S, family_tables
from benchmarks.stats import median_iqr, performance_profile, ratios_to_best, shifted_geometric_mean, win_matrix
from benchmarks.tables import RUNS_COLUMNS

INF = math.inf
# problems x solvers (A, B, C); C never succeeds
COSTS = np.array([
    [1.0, 1.0 + 1e-9, INF],  # p0: A and B tie (within 1e-6)
    [2.0, 3.0, INF],         # p1: A better
    [INF, 4.0, INF],         # p2: A fails, B wins
    [5.0, INF, INF],         # p3: B fails, A wins
])


def test_shifted_geometric_mean():
    assert shifted_geometric_mean([1, 10, 100]) == pytest.approx(10.0)  # (1 * 10 * 100)^(1/3)
    assert shifted_geometric_mean([1, 10, 100], 1.0) == pytest.approx((2 * 11 * 101) ** (1 / 3) - 1)
    assert shifted_geometric_mean([4.0, INF, np.nan, 9.0]) == pytest.approx(6.0)  # non-finite entries ignored
    assert math.isnan(shifted_geometric_mean([]))
    with pytest.raises(ValueError):
        shifted_geometric_mean([0.0, 1.0])  # log(0) without a shift


def test_ratios_to_best():
    r = ratios_to_best(COSTS)
    np.testing.assert_allclose(r[:, 0], [1.0, 1.0, INF, 1.0])
    np.testing.assert_allclose(r[:, 1], [1.0 + 1e-9, 1.5, 1.0, INF])
    assert np.isinf(r[:, 2]).all()
    shifted = ratios_to_best(np.array([[1.0, 3.0, np.nan]]), shift=1.0)
    np.testing.assert_allclose(shifted[0, :2], [1.0, 2.0])  # (3 + 1) / (1 + 1)
    assert np.isnan(shifted[0, 2])


def test_win_matrix_with_ties_failures_and_a_planner_that_never_succeeds():
    wm = win_matrix(COSTS)
    # A vs B: wins p1, p3; tie p0; loss p2
    assert (wm.wins[0, 1], wm.ties[0, 1], wm.losses[0, 1], wm.both_failed[0, 1]) == (2, 1, 1, 0)
    assert (wm.wins[1, 0], wm.ties[1, 0], wm.losses[1, 0]) == (1, 1, 2)
    # A vs C: A succeeds on p0, p1, p3; both fail on p2
    assert (wm.wins[0, 2], wm.ties[0, 2], wm.losses[0, 2], wm.both_failed[0, 2]) == (3, 0, 0, 1)
    # B vs C: B succeeds on p0, p1, p2; both fail on p3
    assert (wm.wins[1, 2], wm.both_failed[1, 2]) == (3, 1)
    assert wm.wins[2].sum() == 0 and wm.ties[2].sum() == 0
    assert (wm.problems == 4).all()
    np.testing.assert_array_equal(wm.losses, wm.wins.T)
    # a problem one solver did not run on is left out of its pairs
    x = COSTS.copy()
    x[1, 1] = np.nan
    wm2 = win_matrix(x)
    assert (wm2.problems[0, 1], wm2.wins[0, 1]) == (3, 1)


def test_performance_profile():
    taus, rho = performance_profile(ratios_to_best(COSTS))
    # ratios: A [1, 1, inf, 1], B [1 + 1e-9, 1.5, 1, inf], C all inf
    np.testing.assert_allclose(taus, [1.0, 1.0 + 1e-9, 1.5])
    np.testing.assert_allclose(rho[0], [0.75, 0.75, 0.75])
    np.testing.assert_allclose(rho[1], [0.25, 0.5, 0.75])
    np.testing.assert_allclose(rho[2], [0.0, 0.0, 0.0])
    _, at = performance_profile(ratios_to_best(COSTS), taus=[2.0])
    np.testing.assert_allclose(at[:, 0], [0.75, 0.75, 0.0])


def test_median_iqr():
    assert median_iqr([0.0, 0.5, 0.0, INF]) == pytest.approx((0.0, 0.0, 0.25))  # sorted 0, 0, 0.5
    assert all(math.isnan(v) for v in median_iqr([np.nan]))


def runs_frame(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame([{**dict.fromkeys(RUNS_COLUMNS), **r} for r in rows], columns=list(RUNS_COLUMNS))
    return df.astype({k: c.dtype for k, c in RUNS_COLUMNS.items()})


def test_family_tables_by_hand():
    # family F, problems p1..p3, planners A, B and C (never succeeds); time limit 10 s
    cost = {"A": [10.0, 20.0, None], "B": [10.0, 30.0, 40.0], "C": [None, None, None]}
    time = {"A": [1.0, 2.0, 3.0], "B": [0.5, 0.5, 0.5], "C": [4.0, 4.0, 4.0]}
    rows = []
    for lab in "ABC":
        for p in range(3):
            ok = cost[lab][p] is not None
            rows.append({"run_id": f"{lab}{p}", "run_index": len(rows), "suite": "t", "scenario": f"F/{p:04d}",
                         "family": "F", "sweep": "{}", "label": lab, "planner": f"planner{lab}",
                         "options": json.dumps({}), "seed": 0, "time_limit_s": 10.0,
                         "status": "exact" if ok else "failed", "valid": ok if ok else None,
                         "static_cost": cost[lab][p], "time_s": time[lab][p]})
    summary, wins, profiles = family_tables(runs_frame(rows))
    s = summary.set_index("label")
    assert list(s.index) == ["A", "B", "C"]
    assert list(s["successes"]) == [2, 3, 0] and list(s["runs"]) == [3, 3, 3]
    assert s.loc["A", "success_rate"] == pytest.approx(2 / 3)
    assert list(s["solved_problems"]) == [2, 3, 0]
    # best known: 10, 20, 40. A optimal on p1, p2; B on p1, p3
    assert s.loc["A", "optimal_fraction"] == pytest.approx(2 / 3)
    assert s.loc["B", "optimal_fraction"] == pytest.approx(2 / 3)
    assert s.loc["C", "optimal_fraction"] == 0.0
    # gaps: A [0, 0]; B [0, 0.5, 0] -> median 0, quartiles 0 and 0.25
    assert (s.loc["B", "gap_to_best_median"], s.loc["B", "gap_to_best_q1"], s.loc["B", "gap_to_best_q3"]) == (
        pytest.approx(0.0), pytest.approx(0.0), pytest.approx(0.25))
    assert math.isnan(s.loc["C", "gap_to_best_median"])
    # cost ratios with failures as the penalty: A [1, 1, P], B [1, 1.5, 1], C [P, P, P]
    P = COST_FAILURE_PENALTY
    assert s.loc["A", "cost_sgm_ratio"] == pytest.approx(P ** (1 / 3))
    assert s.loc["B", "cost_sgm_ratio"] == pytest.approx(1.5 ** (1 / 3))
    assert s.loc["C", "cost_sgm_ratio"] == pytest.approx(P)
    # time: failures count as the 10 s limit: A [1, 2, 10], B [0.5] * 3, C [10] * 3
    h = TIME_SHIFT_S
    assert s.loc["A", "time_sgm_s"] == pytest.approx(((1 + h) * (2 + h) * (10 + h)) ** (1 / 3) - h)
    assert s.loc["C", "time_sgm_s"] == pytest.approx(10.0)
    assert s.loc["B", "time_sgm_ratio"] == pytest.approx(1.0)
    assert s.loc["A", "time_sgm_ratio"] == pytest.approx(
        ((1 + h) * (2 + h) * (10 + h) / (0.5 + h) ** 3) ** (1 / 3))
    assert s.loc["A", "success_rate_ci_lo"] < 2 / 3 < s.loc["A", "success_rate_ci_hi"]
    assert (s["time_shift_s"] == h).all() and (s["cost_failure_penalty"] == P).all()
    # win matrix: A vs B tie p1, win p2, loss p3; C loses everything
    w = wins.set_index(["label", "opponent"])
    assert tuple(w.loc[("A", "B"), ["wins", "ties", "losses", "both_failed"]]) == (1, 1, 1, 0)
    assert tuple(w.loc[("A", "C"), ["wins", "ties", "losses", "both_failed"]]) == (2, 0, 0, 1)
    assert tuple(w.loc[("C", "B"), ["wins", "losses"]]) == (0, 3)
    assert w.loc[("B", "C"), "win_rate"] == pytest.approx(1.0)
    # profiles: cost ratios to the best known, time ratios of successful runs
    np.testing.assert_allclose(profiles["F"]["cost"][:, 1], [1.0, 1.5, 1.0])
    assert np.isinf(profiles["F"]["time"][:, 2]).all()
    assert math.isnan(s.loc["A", "gap_to_continuous_optimum_median"])  # no continuous optimum column
    # with the column (another helper adds it to runs.csv): optima 8, 16, 32
    df = runs_frame(rows)
    df["continuous_optimum_static_cost"] = [8.0, 16.0, 32.0] * 3
    s2 = family_tables(df)[0].set_index("label")
    assert s2.loc["A", "gap_to_continuous_optimum_median"] == pytest.approx(0.25)  # 10/8 - 1, 20/16 - 1
    assert s2.loc["B", "gap_to_continuous_optimum_median"] == pytest.approx(0.25)  # 0.25, 0.875, 0.25
    assert s2.loc["B", "gap_to_continuous_optimum_q3"] == pytest.approx(0.5625)  # 0.25 + 0.5 * 0.625

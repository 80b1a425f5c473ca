"""The terminal summary's honesty: units in its headers, and why a median has no confidence interval."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.report.summary import RunData, format_summary, min_successes_for_ci, summary_markdown
from benchmarks.stats import median_ci
from benchmarks.tables import PROGRESS_COLUMNS, RUNS_COLUMNS, empty_frame


def _runs(n: int, costs: np.ndarray) -> pd.DataFrame:
    rows = []
    for s in range(n):
        row = dict.fromkeys(RUNS_COLUMNS)
        row.update(run_id=f"r{s}", run_index=s, suite="t", scenario="two-link", sweep="{}", label="rrtstar@5s",
                   planner="rrtstar", options="{}", seed=s, time_limit_s=5.0, status="exact", message="", valid=True,
                   static_cost=float(costs[s]), time_s=0.1 + 0.01 * s, stats="{}", worker="", finished_at="")
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(RUNS_COLUMNS))
    return df.astype({c: col.dtype for c, col in RUNS_COLUMNS.items()})


def _run(n: int) -> RunData:
    costs = np.linspace(10.0, 12.0, n)
    return RunData(dir=Path("x"), meta={}, runs=_runs(n, costs), progress=empty_frame(PROGRESS_COLUMNS),
                   summary=None)


def test_the_interval_threshold_is_the_statistics_one():
    k = min_successes_for_ci()
    assert np.isnan(median_ci(np.arange(k - 1.0)).lo) and not np.isnan(median_ci(np.arange(float(k))).lo)


def test_few_successes_say_why_there_is_no_interval():
    text = format_summary(_run(3))
    header = next(ln for ln in text.splitlines() if ln.startswith("planner"))
    assert "[95% CI]" not in header  # no empty interval header
    assert "time_s [s] median" in header and "static_cost [(N·m)^2·rad] median" in header
    assert "†" in text and f"needs at least {min_successes_for_ci()} successes" in text
    assert "†" in summary_markdown(_run(3))


def test_enough_successes_show_the_interval_and_no_note():
    text = format_summary(_run(9))
    header = next(ln for ln in text.splitlines() if ln.startswith("planner"))
    assert "static_cost [(N·m)^2·rad] median [95% CI]" in header
    assert "†" not in text and "needs at least" not in text
    m = median_ci(np.linspace(10.0, 12.0, 9))
    assert f"[{m.lo:.4g}, {m.hi:.4g}]" in text

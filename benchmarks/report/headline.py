"""The README's results tables, rendered from a run directory (``liftbench report DIR --headline FILE``).

Two Markdown tables of planner label x scenario, read from ``summary.csv`` and ``optima.csv``:

* path optimality: the median static cost of the successful runs relative to the problem's
  continuous optimum (``gap_to_continuous_optimum``), the median planning time, and the
  successes;
* the dynamic ruler: the median of ``dynamic_cost_N2m2s`` (the cheapest timing of each path under
  every limit, at T when it is feasible there), the median time-optimal duration
  ``min_duration_s``, and the share of successful runs whose path can be timed within T.

A line per scenario gives its continuous optimum with its error bar. Nothing is computed here
that the summary does not hold, so the README's figures are exactly those of the run.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from benchmarks.report.summary import RunData


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _g(x: Any, digits: int = 3) -> str:
    v = _num(x)
    if math.isnan(v):
        return "–"
    return f"{v:.{digits}g}" if abs(v) < 10 ** digits else f"{v:.3g}"


def _pct(x: Any) -> str:
    v = _num(x)
    return "–" if math.isnan(v) else f"{100 * v:+.1f}%"


def _pivot(summary: pd.DataFrame, cell: Any) -> tuple[list[str], list[str], dict[tuple[str, str], str]]:
    scen = list(dict.fromkeys(summary["scenario"]))
    labels = list(dict.fromkeys(summary["label"]))
    cells = {(str(r["label"]), str(r["scenario"])): cell(r) for _, r in summary.iterrows()}
    return labels, scen, cells


def _table(labels: list[str], scen: list[str], cells: dict[tuple[str, str], str]) -> str:
    lines = ["| planner | " + " | ".join(scen) + " |", "|---|" + "---:|" * len(scen)]
    for lab in labels:
        lines.append(f"| {lab} | " + " | ".join(cells.get((lab, s), "") for s in scen) + " |")
    return "\n".join(lines)


def headline_markdown(run: RunData) -> str:
    """The two tables and the optima line (Markdown); the run must be finished (summary.csv)."""
    if run.summary is None:
        raise ValueError(f"{run.dir}: no summary.csv (the run is not finished)")
    s = run.summary[run.summary["sweep"].astype(str) == "{}"] if "sweep" in run.summary else run.summary
    if s.empty:
        s = run.summary

    def optimality(r: pd.Series) -> str:
        ok = f"{int(r['successes'])}/{int(r['runs'])}"
        if not int(r["successes"]):
            return f"– · {ok}"
        return f"{_pct(r.get('gap_to_continuous_optimum'))} · {_g(r.get('time_s_median'), 2)} s · {ok}"

    def dynamic(r: pd.Series) -> str:
        if not int(r["successes"]):
            return "–"
        share = _num(r.get("feasible_at_T_share"))
        feas = "–" if math.isnan(share) else f"{100 * share:.0f}%"
        return f"{_g(r.get('dynamic_cost_N2m2s_median'))} · {_g(r.get('min_duration_s_median'), 2)} s · {feas}"

    out = []
    if run.optima is not None and len(run.optima):
        parts = []
        for _, o in run.optima.iterrows():
            est, bar = _num(o.get("continuous_optimum_static_cost")), _num(o.get("error_bar"))
            rel = bar / est if est and not math.isnan(bar) else math.nan
            name = o["scenario"] if str(o.get("sweep", "{}")) == "{}" else o["problem"]
            parts.append(f"{name} {est:.6g} ± {bar:.3g} ({100 * rel:.2f} %)" if not math.isnan(est) else f"{name} –")
        out.append("Continuous optimum per problem (estimate ± error bar, (N·m)²·rad): " + "; ".join(parts) + ".")
        out.append("")
    out.append("Static cost against the continuous optimum · median planning time · successes:")
    out.append("")
    out.append(_table(*_pivot(s, optimality)))
    out.append("")
    out.append("Dynamic cost under the ruler, (N·m)²·s · time-optimal duration · share of successful runs "
               "feasible within the scenario's T:")
    out.append("")
    out.append(_table(*_pivot(s, dynamic)))
    return "\n".join(out) + "\n"

"""``liftbench compare DIR_A DIR_B``: what changed between two run directories, with a verdict per quantity.

For every problem (scenario x sweep point) x label present in both runs (A the baseline, B
the candidate), and for each quantity:

- **success rate** (success = status ``exact`` and a valid path, as in the summary): the
  change B - A and the two-sided p-value of **Fisher's exact test** on the 2x2 table
  (successes, failures) x (A, B);
- **each metric** (``--metric``, default :data:`DEFAULT_METRICS`), over successful runs: the
  medians of A and B, and the shift B - A estimated by **Hodges-Lehmann** (the median of all
  pairwise differences y_j - x_i) with the distribution-free **confidence interval from the
  Mann-Whitney null distribution** ([d_(k), d_(mn-k+1)] of the sorted differences, k from the
  exact distribution of U without ties; Hollander & Wolfe, ch. 4), and the two-sided p-value of
  the **Mann-Whitney U test** (exact when no value is tied and m*n <= :data:`EXACT_LIMIT`, else
  the normal approximation with tie and continuity corrections, as ``scipy.stats.mannwhitneyu``).

Verdicts at significance level ``alpha`` (default 0.05), per quantity:

- ``same``: no difference detectable at ``alpha``; identical samples (sorted, value for value
  within a relative :data:`RTOL` = 1e-9, ``--rtol``), e.g. deterministic planners or seeded
  iteration-budget runs, always give ``same``;
- ``better`` / ``worse``: p < alpha and the shift in the metric's good / bad direction
  (:func:`direction`: lower is better for costs, times, lengths and memory; higher for margins
  and clearance);
- ``changed``: p < alpha for a quantity whose direction is undefined (e.g. ``n_waypoints``);
- ``n/a``: no test possible (no successful run on one side).

A deterministic planner (``stochastic`` False in its class) whose values are constant on both
sides but differ gets ``better`` / ``worse`` without a test (its spread is zero, one seed is
enough). The group's verdict is ``worse`` if any quantity is worse, else ``better`` if any is
better, else ``changed`` if any changed, else ``same``. No correction for multiple comparisons
is made: with many groups and metrics, a few ``better`` / ``worse`` verdicts at alpha = 0.05 are
expected by chance between two wall-time runs of stochastic planners; iteration-budget entries
and deterministic planners reproduce exactly and give ``same``.

Groups present in only one run are listed apart (verdict ``only_in_a`` / ``only_in_b``).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as _sps

from benchmarks.errors import LiftbenchError
from benchmarks.report.summary import RunData, _md_table, _text_table, success_mask, sweep_text
from benchmarks.tables import RUNS_COLUMNS, Column, read_table, write_table

DEFAULT_METRICS: tuple[str, ...] = ("static_cost", "static_cost_smoothed", "dynamic_cost_N2m2s", "min_duration_s")
# columns renamed since: new name -> the name older run directories have
RENAMED = {"min_duration_s": "toppra_duration_s"}
EXACT_LIMIT = 10_000  # m * n up to which the Mann-Whitney null distribution is computed exactly
# samples that match value for value within this relative tolerance are the same: a change in the last
# bits (another summation order in the evaluator) is numerical noise, not a planner that changed
RTOL = 1e-9

LOWER_IS_BETTER = frozenset({
    "static_cost", "static_cost_smoothed", "dynamic_cost_N2m2s", "min_duration_s", "joint_path_length_rad",
    "tip_path_length_m", "jerk_integral_rad2ps5", "optimality_gap", "time_s", "cpu_s", "peak_rss_MB",
    "eval_time_s", "planner_cost", "build_time_s", "search_time_s", "solve_time_s",
})
HIGHER_IS_BETTER = frozenset({"static_torque_margin", "dynamic_torque_margin", "min_clearance_m", "success_rate"})

VERDICTS = ("same", "better", "worse", "changed", "n/a", "only_in_a", "only_in_b")

COMPARE_COLUMNS: dict[str, Column] = {
    "scenario": Column("str", "", "scenario name"),
    "sweep": Column("str", "", "JSON object of the sweep point"),
    "label": Column("str", "", "planner entry label"),
    "planner": Column("str", "", "planner name"),
    "quantity": Column("str", "", "success_rate or a runs.csv metric"),
    "direction": Column("str", "", "lower, higher (is better) or undefined"),
    "n_a": Column("Int64", "", "runs (success_rate) or successful runs with a finite value (metrics) in A"),
    "n_b": Column("Int64", "", "the same in B"),
    "a": Column("float64", "metric's unit", "A's success rate, or median of the metric over A's successes"),
    "b": Column("float64", "metric's unit", "the same for B"),
    "change": Column("float64", "metric's unit", "b - a"),
    "shift": Column("float64", "metric's unit", "Hodges-Lehmann estimate of the shift B - A (metrics)"),
    "shift_ci_lo": Column("float64", "metric's unit", "low end of the shift's 1 - alpha interval (Mann-Whitney)"),
    "shift_ci_hi": Column("float64", "metric's unit", "high end of the shift's 1 - alpha interval"),
    "p_value": Column("float64", "", "two-sided p-value (Fisher exact for success_rate, Mann-Whitney U for metrics)"),
    "test": Column("str", "", "fisher_exact, mann_whitney_exact, mann_whitney_normal, identical, deterministic"),
    "alpha": Column("float64", "", "significance level of the verdict"),
    "verdict": Column("str", "", "same, better, worse, changed, n/a, only_in_a, only_in_b"),
    "group_verdict": Column("str", "", "the verdict of the problem x label (worst of its quantities)"),
    "note": Column("str", "", "why, when the verdict needs a word"),
}


def direction(quantity: str) -> int:
    """-1 when lower is better, +1 when higher is better, 0 when undefined."""
    if quantity in LOWER_IS_BETTER:
        return -1
    if quantity in HIGHER_IS_BETTER:
        return 1
    return 0


_DIRECTION_WORD = {-1: "lower", 1: "higher", 0: "undefined"}


# ---------------------------------------------------------------- statistics


@dataclass(frozen=True)
class MannWhitney:
    """The Mann-Whitney comparison of samples x (A) and y (B).

    Attributes:
        u: U statistic of y: #(y_j > x_i) + 0.5 #(y_j == x_i), in [0, m n].
        p_value: two-sided p-value.
        method: "exact" or "normal".
        shift, lo, hi: Hodges-Lehmann shift y - x and its interval (NaN when the samples
            are too small for the confidence level).
    """

    u: float
    p_value: float
    method: str
    shift: float
    lo: float
    hi: float


def u_null_pmf(m: int, n: int) -> np.ndarray:
    """P(U = u), u = 0..m n, of the Mann-Whitney U statistic without ties under H0.

    From the generating function prod_{i=1..m} (1 - q^(n+i)) / (1 - q^i) divided by C(m+n, m).
    """
    size = m * n + 1
    c = np.zeros(size)
    c[0] = 1.0
    for i in range(1, m + 1):
        c[n + i:] -= c[:size - n - i].copy()  # times (1 - q^(n+i))
        for r in range(i):  # divided by (1 - q^i): c_j += c_(j-i), a running sum along each residue mod i
            c[r::i] = np.cumsum(c[r::i])
    return c / math.comb(m + n, m)


def _tie_sd(x: np.ndarray, y: np.ndarray) -> float:
    m, n = len(x), len(y)
    N = m + n
    _, t = np.unique(np.concatenate([x, y]), return_counts=True)
    tie = float((t ** 3 - t).sum())
    return math.sqrt(m * n / 12.0 * ((N + 1) - tie / (N * (N - 1))))


def mann_whitney(x: Any, y: Any, alpha: float = 0.05) -> MannWhitney:
    """Mann-Whitney U test and Hodges-Lehmann shift (y - x) with its 1 - alpha interval.

    Args:
        x, y: 1-D samples (finite floats), sizes m, n >= 1.
        alpha: the interval's level is 1 - alpha (exact ranks when m n <= EXACT_LIMIT).
    """
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    m, n = len(x), len(y)
    if m == 0 or n == 0:
        raise ValueError("mann_whitney needs two non-empty samples")
    d = np.sort((y[:, None] - x[None, :]).ravel())
    mn = m * n
    u = float((d > 0).sum() + 0.5 * (d == 0).sum())
    ties = len(np.unique(np.concatenate([x, y]))) < m + n
    exact = mn <= EXACT_LIMIT
    pmf = u_null_pmf(m, n) if exact else None
    if exact and not ties:
        assert pmf is not None
        big = round(max(u, mn - u))
        p = min(1.0, 2.0 * float(pmf[big:].sum()))
        method = "exact"
    else:
        sd = _tie_sd(x, y)
        if sd == 0.0:
            p = 1.0
        else:
            z = (max(u, mn - u) - mn / 2.0 - 0.5) / sd
            p = min(1.0, 2.0 * float(_sps.norm.sf(z)))
        method = "normal"
    # interval: k = #{u : P(U <= u) <= alpha / 2}; [d_(k), d_(mn - k + 1)] (1-based)
    if pmf is not None:
        k = int((np.cumsum(pmf) <= alpha / 2.0 * (1 + 1e-12)).sum())
    else:
        zc = float(_sps.norm.ppf(1.0 - alpha / 2.0))
        k = math.floor(mn / 2.0 + 0.5 - zc * math.sqrt(mn * (m + n + 1) / 12.0))
    lo, hi = (float(d[k - 1]), float(d[mn - k])) if k >= 1 else (math.nan, math.nan)
    return MannWhitney(u=u, p_value=p, method=method, shift=float(np.median(d)), lo=lo, hi=hi)


def fisher_exact_p(k_a: int, n_a: int, k_b: int, n_b: int) -> float:
    """Two-sided p-value of Fisher's exact test on [[k_a, n_a - k_a], [k_b, n_b - k_b]].

    The sum of the hypergeometric probabilities (margins fixed) of every table no more
    probable than the observed one, in exact integer arithmetic.
    """
    if not (0 <= k_a <= n_a and 0 <= k_b <= n_b):
        raise ValueError(f"need 0 <= k <= n, got {k_a}/{n_a}, {k_b}/{n_b}")
    K, N = k_a + k_b, n_a + n_b
    if N == 0:
        return 1.0
    weight = {x: math.comb(n_a, x) * math.comb(n_b, K - x) for x in range(max(0, K - n_b), min(n_a, K) + 1)}
    obs = weight[k_a]
    return float(min(Fraction(1), Fraction(sum(w for w in weight.values() if w <= obs), math.comb(N, K))))


# ---------------------------------------------------------------- comparison


@dataclass
class Comparison:
    """The result of :func:`compare_runs`.

    Attributes:
        rows: one row per group x quantity (columns :data:`COMPARE_COLUMNS`), groups in A's order,
            then the groups present in only one run.
        alpha: significance level.
        metrics: the metrics compared.
        dir_a, dir_b: the run directories.
    """

    rows: pd.DataFrame
    alpha: float
    metrics: tuple[str, ...]
    dir_a: Path
    dir_b: Path

    @property
    def worse(self) -> bool:
        return bool((self.rows["verdict"] == "worse").any())


def _deterministic(planner: str) -> bool:
    """Is the planner known to be deterministic (registered here, ``stochastic`` False)?"""
    from planners.base import PlannerError, planner_class

    try:
        return not planner_class(planner).stochastic
    except PlannerError:
        return False


def _directed(delta: float, sign: int) -> str:
    if sign == 0 or delta == 0 or not math.isfinite(delta):
        return "changed"
    return "better" if delta * sign > 0 else "worse"


def _success_row(ga: pd.DataFrame, gb: pd.DataFrame, oka: pd.Series, okb: pd.Series, alpha: float,
                 det: bool) -> dict[str, Any]:
    n_a, n_b, k_a, k_b = len(ga), len(gb), int(oka.sum()), int(okb.sum())
    ra, rb = k_a / n_a, k_b / n_b
    p = fisher_exact_p(k_a, n_a, k_b, n_b)
    row = {"quantity": "success_rate", "n_a": n_a, "n_b": n_b, "a": ra, "b": rb, "change": rb - ra,
           "p_value": p, "test": "fisher_exact", "note": ""}
    if det and ra in (0.0, 1.0) and rb in (0.0, 1.0) and ra != rb:
        row.update(verdict=_directed(rb - ra, 1), test="deterministic",
                   note="deterministic planner: every run succeeded on one side and failed on the other")
    else:
        row["verdict"] = _directed(rb - ra, 1) if p < alpha else "same"
    return row


def _matches(xa: np.ndarray, xb: np.ndarray, rtol: float) -> bool:
    """Equal samples: the same size and, sorted, equal value for value within ``rtol`` (inf equal to inf)."""
    if len(xa) != len(xb):
        return False
    a, b = np.sort(xa), np.sort(xb)
    return bool(np.all((a == b) | (np.abs(a - b) <= rtol * np.maximum(np.abs(a), np.abs(b)))))


def _metric_row(q: str, xa: np.ndarray, xb: np.ndarray, alpha: float, det: bool,
                rtol: float = RTOL) -> dict[str, Any]:
    sign = direction(q)
    row: dict[str, Any] = {"quantity": q, "n_a": len(xa), "n_b": len(xb), "note": ""}
    if len(xa) == 0 or len(xb) == 0:
        side = "A" if len(xa) == 0 else "B"
        row.update(verdict="n/a", note=f"no successful run with a finite {q} in {side}", test="",
                   a=float(np.median(xa)) if len(xa) else math.nan, b=float(np.median(xb)) if len(xb) else math.nan)
        row["change"] = row["b"] - row["a"]
        return row
    ma, mb = float(np.median(xa)), float(np.median(xb))
    row.update(a=ma, b=mb, change=mb - ma)
    if _matches(xa, xb, rtol):
        row.update(verdict="same", test="identical", p_value=1.0, shift=0.0, shift_ci_lo=0.0, shift_ci_hi=0.0)
        if not np.array_equal(np.sort(xa), np.sort(xb)):
            row["note"] = f"equal within a relative {rtol:g}"
        return row
    if (det and _matches(np.full(len(xa), xa[0]), xa, rtol) and _matches(np.full(len(xb), xb[0]), xb, rtol)
            and not _matches(xa[:1], xb[:1], rtol)):
        row.update(verdict=_directed(mb - ma, sign), test="deterministic", shift=mb - ma, shift_ci_lo=mb - ma,
                   shift_ci_hi=mb - ma, note="deterministic planner: constant on both sides, the value changed")
        return row
    fa, fb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    if len(fa) == 0 or len(fb) == 0:
        row.update(verdict="n/a", test="", note=f"no finite {q} on one side (inf values are not ranked)")
        return row
    if len(fa) < len(xa) or len(fb) < len(xb):
        row["note"] = "inf values left out of the test"
    mw = mann_whitney(fa, fb, alpha)
    row.update(shift=mw.shift, shift_ci_lo=mw.lo, shift_ci_hi=mw.hi, p_value=mw.p_value,
               test=f"mann_whitney_{mw.method}")
    if mw.p_value < alpha:
        row["verdict"] = _directed(mw.shift if mw.shift != 0 else mb - ma, sign)
    else:
        row["verdict"] = "same"
    if math.isnan(mw.lo):
        row["note"] = "; ".join(x for x in (row["note"], f"too few successes for a {100 * (1 - alpha):g} % "
                                                         "interval") if x)
    return row


def _group_verdict(verdicts: list[str]) -> str:
    for v in ("worse", "better", "changed", "same"):
        if v in verdicts:
            return v
    return "n/a"


def _keys(runs: pd.DataFrame) -> pd.Series:
    return pd.Series(list(zip(runs["scenario"], runs["sweep"], runs["label"], strict=True)), index=runs.index)


def check_metrics(metrics: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """The metric names, checked against the numeric columns of runs.csv."""
    numeric = [c for c, col in RUNS_COLUMNS.items() if col.dtype in ("float64", "Int64")
               and c not in ("run_index", "seed", "time_limit_s", "max_iterations")]
    bad = [m for m in metrics if m not in numeric]
    if bad or not metrics:
        raise LiftbenchError(f"--metric: {', '.join(bad) or '(empty)'} is not a numeric column of runs.csv; "
                             f"valid: {', '.join(numeric)}")
    return tuple(dict.fromkeys(metrics))


KEY_COLUMNS = ("scenario", "sweep", "label", "planner", "status", "valid")


def _runs_of(run: RunData | Path | str, metrics: tuple[str, ...]) -> tuple[Path, pd.DataFrame]:
    """(directory, runs.csv with the columns compare needs); a run of another liftbench version reads too."""
    if isinstance(run, RunData):
        return run.dir, run.runs
    d = Path(run)
    if not (d / "runs.csv").exists():
        raise LiftbenchError(f"{d}: not a run directory (no runs.csv)")
    with open(d / "runs.csv") as fh:
        header = fh.readline().strip().split(",")
    old = {new: was for new, was in RENAMED.items() if new in metrics and new not in header and was in header}
    if not old:
        return d, read_table(d / "runs.csv", RUNS_COLUMNS, only=(*KEY_COLUMNS, *metrics))
    cols = dict(RUNS_COLUMNS)
    for new, was in old.items():
        cols[was] = RUNS_COLUMNS[new]
    df = read_table(d / "runs.csv", cols, only=(*KEY_COLUMNS, *(old.get(m, m) for m in metrics)))
    return d, df.rename(columns={was: new for new, was in old.items()})


def compare_runs(a: RunData | Path | str, b: RunData | Path | str, metrics: tuple[str, ...] = DEFAULT_METRICS,
                 alpha: float = 0.05, rtol: float = RTOL) -> Comparison:
    """Compare run B against run A (see the module docstring).

    ``a`` and ``b``: run directories (only the columns compare needs are read, so a run written
    by another liftbench version compares too) or :class:`RunData`.
    """
    if not 0 < alpha < 1:
        raise LiftbenchError(f"--alpha must be in (0, 1), got {alpha}")
    if not 0 <= rtol < 1:
        raise LiftbenchError(f"--rtol must be in [0, 1), got {rtol}")
    metrics = check_metrics(metrics)
    dir_a, runs_a = _runs_of(a, metrics)
    dir_b, runs_b = _runs_of(b, metrics)
    ra = RunData(dir=dir_a, meta={}, runs=runs_a, progress=pd.DataFrame(), summary=None)
    rb = RunData(dir=dir_b, meta={}, runs=runs_b, progress=pd.DataFrame(), summary=None)
    ka, kb = _keys(ra.runs), _keys(rb.runs)
    oka, okb = success_mask(ra.runs), success_mask(rb.runs)
    order_a, order_b = list(dict.fromkeys(ka)), list(dict.fromkeys(kb))
    in_b = set(order_b)
    rows: list[dict[str, Any]] = []
    for key in order_a:
        if key not in in_b:
            continue
        ga, gb = ra.runs[ka == key], rb.runs[kb == key]
        planner = str(ga["planner"].iloc[0])
        det = _deterministic(planner)
        group = [_success_row(ga, gb, oka[ga.index], okb[gb.index], alpha, det)]
        for q in metrics:
            xa = ga.loc[oka[ga.index], q].astype("float64").to_numpy()
            xb = gb.loc[okb[gb.index], q].astype("float64").to_numpy()
            group.append(_metric_row(q, xa[~np.isnan(xa)], xb[~np.isnan(xb)], alpha, det, rtol))
        gv = _group_verdict([r["verdict"] for r in group])
        for r in group:
            r.update(scenario=key[0], sweep=key[1], label=key[2], planner=planner, alpha=alpha, group_verdict=gv,
                     direction=_DIRECTION_WORD[direction(r["quantity"])])
        rows.extend(group)
    for side, order, other, runs in (("a", order_a, in_b, ra.runs), ("b", order_b, set(order_a), rb.runs)):
        keys = _keys(runs)
        for key in order:
            if key in other:
                continue
            planner = str(runs.loc[keys == key, "planner"].iloc[0])
            rows.append({"scenario": key[0], "sweep": key[1], "label": key[2], "planner": planner, "quantity": "",
                         "direction": "", "n_a": int((keys == key).sum()) if side == "a" else 0,
                         "n_b": int((keys == key).sum()) if side == "b" else 0, "alpha": alpha,
                         "verdict": f"only_in_{side}", "group_verdict": f"only_in_{side}",
                         "note": f"present only in run {side.upper()}"})
    df = pd.DataFrame(rows, columns=list(COMPARE_COLUMNS))
    for c in ("note", "test", "direction", "quantity"):
        df[c] = df[c].fillna("")
    df = df.astype({c: col.dtype for c, col in COMPARE_COLUMNS.items()})
    return Comparison(rows=df, alpha=alpha, metrics=metrics, dir_a=ra.dir, dir_b=rb.dir)


# ---------------------------------------------------------------- output


def _g(x: Any) -> str:
    if x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x)):
        return "–"
    x = float(x)
    return ("inf" if x > 0 else "-inf") if math.isinf(x) else f"{x:.4g}"


def _unit(q: str) -> str:
    if q == "success_rate":
        return ""
    unit = RUNS_COLUMNS[q].unit if q in RUNS_COLUMNS else ""
    return f" [{unit}]" if unit else ""


def _table(cmp: Comparison) -> tuple[list[str], list[list[str]]]:
    headers = ["problem", "label", "quantity [unit]", "A", "B", "B - A", "shift [CI]", "p", "verdict"]
    body = []
    both = cmp.rows[~cmp.rows["verdict"].isin(["only_in_a", "only_in_b"])]
    for r in both.itertuples():
        problem = r.scenario + (f" ({sweep_text(r.sweep)})" if sweep_text(r.sweep) else "")
        if r.quantity == "success_rate":
            a, b = f"{100 * r.a:.0f}% of {r.n_a}", f"{100 * r.b:.0f}% of {r.n_b}"
            ch, shift = f"{100 * r.change:+.0f}%", ""
        else:
            a, b, ch = _g(r.a), _g(r.b), _g(r.change)
            shift = _g(r.shift) + ("" if pd.isna(r.shift_ci_lo) else f" [{_g(r.shift_ci_lo)}, {_g(r.shift_ci_hi)}]")
        verdict = r.verdict + (f" ({r.note})" if r.note else "")
        body.append([problem, r.label, r.quantity + _unit(r.quantity), a, b, ch, shift, _g(r.p_value), verdict])
    return headers, body


def _apart(cmp: Comparison) -> list[str]:
    """One line per side: each label present only there, with its problems."""
    out = []
    for side in ("a", "b"):
        rows = cmp.rows[cmp.rows["verdict"] == f"only_in_{side}"]
        if len(rows):
            by_label: dict[str, list[str]] = {}
            for r in rows.itertuples():
                by_label.setdefault(r.label, []).append(
                    r.scenario + (f" ({sweep_text(r.sweep)})" if sweep_text(r.sweep) else ""))
            items = [f"{label} on {', '.join(problems)}" for label, problems in by_label.items()]
            out.append(f"only in {side.upper()} ({cmp.dir_a if side == 'a' else cmp.dir_b}): " + "; ".join(items))
    return out


def _legend(cmp: Comparison) -> str:
    return (f"A = {cmp.dir_a} (baseline), B = {cmp.dir_b}. Success = status exact and a valid path; success rate: "
            f"Fisher's exact test; metrics over successes: medians, Hodges-Lehmann shift B - A with its "
            f"{100 * (1 - cmp.alpha):g} % Mann-Whitney interval, Mann-Whitney U p-value. Verdicts at alpha = "
            f"{cmp.alpha:g} (no multiple-comparison correction): better / worse in the metric's direction (lower is "
            f"better for costs, times, lengths, memory; higher for success, margins, clearance), changed where the "
            f"direction is undefined, same when no difference is detectable (identical samples are always same).")


def _counts(cmp: Comparison) -> str:
    groups = cmp.rows.drop_duplicates(["scenario", "sweep", "label"])
    counts = groups["group_verdict"].value_counts()
    return "groups: " + ", ".join(f"{v} {int(counts[v])}" for v in VERDICTS if v in counts)


def format_comparison(cmp: Comparison) -> str:
    """The terminal table."""
    headers, body = _table(cmp)
    lines = [_text_table(headers, body), "", _counts(cmp), *_apart(cmp), "", _legend(cmp)]
    return "\n".join(lines)


def comparison_markdown(cmp: Comparison) -> str:
    headers, body = _table(cmp)
    out = [f"# liftbench compare `{cmp.dir_a}` -> `{cmp.dir_b}`", "", _legend(cmp), "", _md_table(headers, body),
           "", _counts(cmp)]
    apart = _apart(cmp)
    if apart:
        out += ["", "## Present in only one run", ""] + [f"- {x}" for x in apart]
    return "\n".join(out) + "\n"


def write_comparison(cmp: Comparison, path: Path | str) -> Path:
    """Write the comparison as CSV (``.csv``, columns :data:`COMPARE_COLUMNS`) or Markdown (``.md``)."""
    path = Path(path)
    if path.suffix == ".csv":
        write_table(path, COMPARE_COLUMNS, cmp.rows)
    elif path.suffix == ".md":
        path.write_text(comparison_markdown(cmp), encoding="utf-8")
    else:
        raise LiftbenchError(f"--out {path}: give a .csv or .md file name")
    return path


def cmd_compare(args: argparse.Namespace) -> int:
    """``liftbench compare DIR_A DIR_B [--metric M,...] [--out FILE] [--fail-on-worse] [--alpha A] [--rtol R]``."""
    metrics = DEFAULT_METRICS
    if args.metric:
        metrics = tuple(m.strip() for m in args.metric.split(",") if m.strip())
    cmp = compare_runs(args.dir_a, args.dir_b, metrics=metrics, alpha=float(args.alpha),
                       rtol=float(getattr(args, "rtol", RTOL)))
    print(format_comparison(cmp))
    for out in args.out or []:
        print(f"wrote {write_comparison(cmp, out)}")
    if args.fail_on_worse and cmp.worse:
        print("liftbench compare: something got worse (--fail-on-worse)", file=sys.stderr)
        return 1
    return 0


__all__ = ["COMPARE_COLUMNS", "DEFAULT_METRICS", "Comparison", "MannWhitney", "cmd_compare", "compare_runs",
           "comparison_markdown", "direction", "fisher_exact_p", "format_comparison", "mann_whitney", "u_null_pmf",
           "write_comparison"]

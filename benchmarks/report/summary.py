"""``liftbench report DIR``: a run directory's summary in the terminal and as ``summary.md``.

Structure (other report writers build on these):

- :func:`load_run` reads a run directory into :class:`RunData` (tables checked against
  their declarations in ``benchmarks.tables``);
- :func:`fill_optimality_gap` and :func:`summary_table` compute the runner's derived
  numbers (also used by the runner when a suite completes);
- :func:`format_summary` (terminal) and :func:`summary_markdown` / :func:`write_summary_md`.

A run counts as a *success* when its status is ``exact`` and the evaluator found its path
valid. Medians and their 95 % intervals are over successful runs; the success rate's
interval is Wilson's.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.errors import LiftbenchError
from benchmarks.stats import median_ci, median_ci_rank, wilson_interval
from benchmarks.tables import (
    RUNS_COLUMNS,
    SUMMARY_COLUMNS,
    SUMMARY_QUANTITIES,
    canonical_json,
    check_run_dir,
    sweep_frame,
)

LATTICE_PLANNER = "dijkstra"
RESOLUTION_OPTION = "resolution_deg"


@dataclass
class RunData:
    """A run directory, read back.

    Attributes:
        dir: the directory.
        meta: meta.json (suite, machine, sessions), {} if absent.
        runs: runs.csv with its declared dtypes.
        progress: progress.csv (possibly empty).
        summary: summary.csv, or None while the run is incomplete.
        optima: optima.csv (the continuous optimum per problem), or None.
    """

    dir: Path
    meta: dict[str, Any]
    runs: pd.DataFrame
    progress: pd.DataFrame
    summary: pd.DataFrame | None
    optima: pd.DataFrame | None = None

    @functools.cached_property
    def sweep(self) -> pd.DataFrame:
        """The runs' sweep JSON expanded into columns (same index as runs)."""
        return sweep_frame(self.runs)

    @property
    def sweep_fields(self) -> list[str]:
        return list(self.sweep.columns)

    def group_key(self, i: Any) -> tuple[str, str]:
        """(scenario, sweep point text) of the run at index i."""
        return str(self.runs.at[i, "scenario"]), sweep_text(self.runs.at[i, "sweep"])

    @property
    def complete(self) -> bool:
        n = self.meta.get("n_runs")
        return self.summary is not None and (n is None or len(self.runs) == n)

    def path(self, run_id: str) -> dict[str, np.ndarray] | None:
        """The arrays saved for a run (``waypoints`` (k, n) rad; ``trajectory_*`` if any), or None."""
        p = self.dir / "paths" / f"{run_id}.npz"
        if not p.exists():
            return None
        with np.load(p) as z:
            return {k: z[k] for k in z.files}


def load_run(run_dir: Path | str) -> RunData:
    """Read a run directory (raises LiftbenchError / TableError if it is not one or a table is malformed)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise LiftbenchError(f"{run_dir}: no such directory")
    tables = check_run_dir(run_dir)
    meta: dict[str, Any] = {}
    if (run_dir / "meta.json").exists():
        try:
            meta = json.loads((run_dir / "meta.json").read_text())
        except json.JSONDecodeError as exc:
            raise LiftbenchError(f"{run_dir / 'meta.json'}: not valid JSON: {exc}") from None
    return RunData(dir=run_dir, meta=meta, runs=tables["runs.csv"], progress=tables["progress.csv"],
                   summary=tables.get("summary.csv"), optima=tables.get("optima.csv"))


# ---------------------------------------------------------------- derived numbers


def success_mask(runs: pd.DataFrame) -> pd.Series:
    """True for runs with status exact and a path the evaluator found valid."""
    valid = runs["valid"].fillna(False).astype(bool) if "valid" in runs else True
    return (runs["status"] == "exact") & valid


def is_scenario_field(key: str) -> bool:
    """Is a sweep key a scenario field (else a planner option)?"""
    from benchmarks.scenarios import ScenarioError, resolve_field

    try:
        resolve_field(key)
        return True
    except ScenarioError:
        return False


def problem_keys(runs: pd.DataFrame) -> pd.Series:
    """Which problem each run solved: scenario + the scenario fields of its sweep point (not planner options)."""
    cache: dict[str, str] = {}

    def key(scenario: str, sweep: str) -> str:
        if sweep not in cache:
            d = json.loads(sweep) if isinstance(sweep, str) and sweep else {}
            cache[sweep] = canonical_json({k: v for k, v in d.items() if is_scenario_field(k)})
        return f"{scenario} {cache[sweep]}"

    return pd.Series([key(s, w) for s, w in zip(runs["scenario"], runs["sweep"], strict=True)],
                     index=runs.index, dtype="str")


def _resolution(options: str) -> float:
    try:
        v = json.loads(options).get(RESOLUTION_OPTION)
    except (json.JSONDecodeError, AttributeError):
        return math.nan
    if isinstance(v, list):
        v = min(v) if v else None
    return float(v) if isinstance(v, int | float) else math.nan


def reference_costs(runs: pd.DataFrame) -> pd.DataFrame:
    """Per problem key: ``best_static_cost`` (any successful run) and ``lattice_optimum_static_cost``.

    The lattice optimum is the static cost of the successful ``dijkstra`` runs at the finest
    resolution present for that problem (NaN without such a run).
    """
    ok = success_mask(runs) & runs["static_cost"].notna()
    keys = problem_keys(runs)
    out = pd.DataFrame(index=pd.Index(sorted(set(keys)), dtype="str"))
    good = runs[ok]
    out["best_static_cost"] = good.groupby(keys[ok])["static_cost"].min().reindex(out.index).astype("float64")
    lat = good[good["planner"] == LATTICE_PLANNER]
    opt = pd.Series(np.nan, index=out.index, dtype="float64")
    if len(lat):
        res = lat["options"].map(_resolution)
        for k, grp in lat.groupby(keys[lat.index]):
            r = res[grp.index]
            finest = r.min() if r.notna().any() else math.nan
            sel = grp[r == finest] if math.isfinite(finest) else grp
            opt[k] = float(sel["static_cost"].min())
    out["lattice_optimum_static_cost"] = opt
    return out


def _gap(cost: pd.Series, ref: pd.Series) -> pd.Series:
    cost = cost.astype("float64")
    ref = ref.astype("float64")
    with np.errstate(divide="ignore", invalid="ignore"):
        g = cost.to_numpy() / ref.to_numpy() - 1.0
    g[~(ref.to_numpy() > 0) | ~np.isfinite(g)] = np.nan
    return pd.Series(g, index=cost.index, dtype="float64")


def fill_optimality_gap(runs: pd.DataFrame) -> pd.DataFrame:
    """runs with ``optimality_gap`` = static_cost / best static cost on its problem - 1 (successful runs only)."""
    runs = runs.copy()
    refs = reference_costs(runs)
    keys = problem_keys(runs)
    best = keys.map(refs["best_static_cost"]).astype("float64")
    gap = _gap(runs["static_cost"], best)
    gap[~success_mask(runs)] = np.nan
    runs["optimality_gap"] = gap.astype(RUNS_COLUMNS["optimality_gap"].dtype)
    return runs


def summary_table(runs: pd.DataFrame, optima: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per scenario x sweep point x label, columns :data:`benchmarks.tables.SUMMARY_COLUMNS`.

    Groups are in the order of their first run in the suite. ``optima``: the run's
    ``optima.csv`` (continuous optimum per problem key), or None (those columns stay empty).
    """
    if len(runs) == 0:
        return pd.DataFrame({c: pd.Series([], dtype=col.dtype) for c, col in SUMMARY_COLUMNS.items()})
    runs = runs.reset_index(drop=True)
    ok = success_mask(runs)
    keys = problem_keys(runs)
    refs = reference_costs(runs)
    cont: dict[str, float] = {}
    if optima is not None and len(optima):
        cont = {str(k): float(v) for k, v in zip(optima["problem"], optima["continuous_optimum_static_cost"],
                                                 strict=True) if pd.notna(v)}
    rows = []
    first = runs.groupby(["scenario", "sweep", "label"], sort=False)["run_index"].min().sort_values(kind="stable")
    for scenario, sweep, label in first.index:
        g = runs[(runs["scenario"] == scenario) & (runs["sweep"] == sweep) & (runs["label"] == label)]
        gok = g[ok[g.index]]
        n, k = len(g), len(gok)
        lo, hi = wilson_interval(k, n)
        pk = keys[g.index[0]]
        best = float(refs.loc[pk, "best_static_cost"])
        lattice = float(refs.loc[pk, "lattice_optimum_static_cost"])
        row: dict[str, Any] = {
            "scenario": scenario, "sweep": sweep, "label": label, "planner": g["planner"].iloc[0],
            "runs": n, "successes": k, "success_rate": k / n if n else math.nan,
            "success_rate_ci_lo": lo, "success_rate_ci_hi": hi,
            "statuses": canonical_json(g["status"].value_counts().sort_index().to_dict()),
        }
        for q in SUMMARY_QUANTITIES:
            m = median_ci(gok[q].astype("float64").to_numpy())
            row[f"{q}_median"], row[f"{q}_ci_lo"], row[f"{q}_ci_hi"] = m.median, m.lo, m.hi
        for flag in ("feasible_at_T", "timing_verified"):
            vals = gok[flag].astype("boolean") if flag in gok else pd.Series([], dtype="boolean")
            row[f"{flag}_share"] = float(vals.fillna(False).mean()) if len(vals) else math.nan
        gaps_best = _gap(gok["static_cost"], pd.Series(best, index=gok.index))
        gaps_lat = _gap(gok["static_cost"], pd.Series(lattice, index=gok.index))
        row["best_static_cost"] = best
        row["gap_to_best"] = median_ci(gaps_best.to_numpy()).median
        row["lattice_optimum_static_cost"] = lattice
        row["gap_to_lattice_optimum"] = median_ci(gaps_lat.to_numpy()).median
        c_opt = cont.get(pk, math.nan)
        row["continuous_optimum_static_cost"] = c_opt
        row["gap_to_continuous_optimum"] = median_ci(
            _gap(gok["static_cost"], pd.Series(c_opt, index=gok.index)).to_numpy()).median
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    return df.astype({c: col.dtype for c, col in SUMMARY_COLUMNS.items()})


# ---------------------------------------------------------------- formatting


def _g(x: Any, digits: int = 4) -> str:
    if x is None or x is pd.NA:
        return "–"
    x = float(x)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


NO_CI_MARK = "†"  # no Markdown meaning, unlike "*"


def min_successes_for_ci(confidence: float = 0.95) -> int:
    """The fewest successes for which the order-statistic interval of a median exists."""
    return next(n for n in range(1, 100) if median_ci_rank(n, confidence) is not None)


def _has_ci(row: pd.Series, q: str) -> bool:
    # one success is "all equal" to median_ci, but a point is no interval for a single run
    return row["successes"] >= 2 and not (pd.isna(row[f"{q}_ci_lo"]) or pd.isna(row[f"{q}_ci_hi"]))


def _ci(row: pd.Series, q: str) -> str:
    """Median [lo, hi]; the bare median when the interval is a point (all equal); median* when it is undefined."""
    med, lo, hi = row[f"{q}_median"], row[f"{q}_ci_lo"], row[f"{q}_ci_hi"]
    s = _g(med)
    if pd.isna(med):
        return s
    if not _has_ci(row, q):
        return s + NO_CI_MARK
    if not (lo == med == hi):
        s += f" [{_g(lo)}, {_g(hi)}]"
    return s


def _head(q: str, rows: pd.DataFrame, what: str = "median") -> str:
    """Column header with the quantity's unit, and "[95% CI]" only when some row shows an interval."""
    unit = RUNS_COLUMNS[q].unit if q in RUNS_COLUMNS else ""
    shown = any(_has_ci(r, q) and not (r[f"{q}_ci_lo"] == r[f"{q}_median"] == r[f"{q}_ci_hi"])
                for _, r in rows.iterrows())
    return f"{q}" + (f" [{unit}]" if unit else "") + f" {what}" + (" [95% CI]" if shown else "")


def _no_ci_note(rows: pd.DataFrame, quantities: tuple[str, ...]) -> str:
    """Why some medians have no interval (empty when every shown median has one)."""
    if not any(pd.notna(r[f"{q}_median"]) and not _has_ci(r, q) for _, r in rows.iterrows() for q in quantities):
        return ""
    return (f"{NO_CI_MARK} no 95 % interval: the order-statistic interval of a median needs at least "
            f"{min_successes_for_ci()} successes (or at least 2, all equal); fewer here")


def _pct(x: Any, signed: bool = True) -> str:
    if x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{100 * float(x):+.1f}%" if signed else f"{100 * float(x):.0f}%"


def sweep_text(sweep: str) -> str:
    d = json.loads(sweep) if isinstance(sweep, str) and sweep else {}
    return ", ".join(f"{k}={v}" for k, v in d.items())


def _summary_of(run: RunData) -> pd.DataFrame:
    if run.summary is not None and run.complete:
        return run.summary
    return summary_table(fill_optimality_gap(run.runs), run.optima)


def _blocks(summary: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """(title, rows) per scenario, one table per scenario-field sweep point; option sweeps become row labels."""
    out: list[tuple[str, pd.DataFrame]] = []
    if len(summary) == 0:
        return out
    s = summary.copy()
    pk = problem_keys(s)
    for key in dict.fromkeys(pk):
        rows = s[pk == key]
        scen = rows["scenario"].iloc[0]
        scen_part = json.loads(key.split(" ", 1)[1])
        title = scen + (f" ({', '.join(f'{k}={v}' for k, v in scen_part.items())})" if scen_part else "")
        out.append((title, rows))
    return out


def _row_label(row: pd.Series) -> str:
    d = json.loads(row["sweep"]) if row["sweep"] else {}
    opt = {k: v for k, v in d.items() if not is_scenario_field(k)}
    return row["label"] + (f" ({', '.join(f'{k}={v}' for k, v in opt.items())})" if opt else "")


CI_QUANTITIES = ("time_s", "static_cost")  # the summary tables' columns with an interval


def _table_rows(rows: pd.DataFrame, wide: bool) -> tuple[list[str], list[list[str]]]:
    headers = ["planner", "success", *(_head(q, rows) for q in CI_QUANTITIES)]
    if wide:
        headers = ["planner", "runs", "success rate [95% CI]", *(_head(q, rows) for q in CI_QUANTITIES),
                   *(_head(q, rows, "median").replace(" [95% CI]", "")
                     for q in ("static_cost_smoothed", "dynamic_cost_N2m2s", "min_duration_s")),
                   "feasible_at_T [% of runs]", _head("peak_rss_MB", rows, "median").replace(" [95% CI]", "")]
    headers += ["gap_to_continuous_optimum [%]", "gap_to_best [%]", "gap_to_lattice_optimum [%]"]
    body = []
    for _, r in rows.iterrows():
        if wide:
            rate = (f"{100 * r['success_rate']:.0f}% [{100 * r['success_rate_ci_lo']:.0f}, "
                    f"{100 * r['success_rate_ci_hi']:.0f}]") if r["runs"] else "–"
            cells = [_row_label(r), str(r["runs"]), rate, _ci(r, "time_s"), _ci(r, "static_cost")]
            cells += [_g(r.get(f"{q}_median")) for q in ("static_cost_smoothed", "dynamic_cost_N2m2s",
                                                          "min_duration_s")]
            cells += [_pct(r.get("feasible_at_T_share"), signed=False), _g(r.get("peak_rss_MB_median"))]
        else:
            cells = [_row_label(r), f"{r['successes']}/{r['runs']}", _ci(r, "time_s"), _ci(r, "static_cost")]
        cells += [_pct(r.get("gap_to_continuous_optimum")), _pct(r["gap_to_best"]),
                  _pct(r["gap_to_lattice_optimum"])]
        body.append(cells)
    return headers, body


def _text_table(headers: list[str], body: list[list[str]]) -> str:
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    for b in body:
        out.append("  ".join((c.ljust(w) if i == 0 else c.rjust(w)) for i, (c, w) in enumerate(zip(b, widths,
                                                                                                   strict=True))))
    return "\n".join(out)


def _md_table(headers: list[str], body: list[list[str]]) -> str:
    def esc(c: str) -> str:
        return c.replace("|", "\\|")

    out = ["| " + " | ".join(esc(h) for h in headers) + " |",
           "|" + "|".join(["---"] + ["---:"] * (len(headers) - 1)) + "|"]
    out += ["| " + " | ".join(esc(c) for c in b) + " |" for b in body]
    return "\n".join(out)


def _incomplete_note(run: RunData) -> str:
    n = run.meta.get("n_runs")
    if run.complete:
        return ""
    return (f"(incomplete run: {len(run.runs)}/{n if n is not None else '?'} runs; finish with "
            f"`liftbench run --resume {run.dir}`)")


def format_summary(run: RunData) -> str:
    """The terminal summary: one small table per scenario (and scenario sweep point)."""
    summary = _summary_of(run)
    name = run.meta.get("suite", {}).get("name", run.dir.name)
    lines = [f"suite {name}: {len(run.runs)} runs in {run.dir}"]
    note = _incomplete_note(run)
    if note:
        lines.append(note)
    for title, rows in _blocks(summary):
        headers, body = _table_rows(rows, wide=False)
        lines += ["", title, _text_table(headers, body)]
        note = _no_ci_note(rows, CI_QUANTITIES)
        if note:
            lines.append(note)
    fails = run.runs[~run.runs["status"].isin(["exact"])]
    if len(fails):
        counts = fails["status"].value_counts().to_dict()
        lines += ["", "not exact: " + ", ".join(f"{k} {v}" for k, v in counts.items())
                  + " (details in summary.md / runs.csv)"]
        lines += _invalid_path_lines(fails)
    lines += ["", "success = status exact and a valid path; medians over successes; gaps: static_cost relative "
                  "to the problem's continuous optimum (optima.csv), to the best any planner found on the "
                  "problem, and to dijkstra at its finest resolution"]
    return "\n".join(lines)


def _invalid_path_lines(fails: pd.DataFrame, limit: int = 10) -> list[str]:
    """One footnote line per run whose delivered path failed the certified check, with the reason."""
    bad = fails[fails["status"] == "invalid_path"]
    out = []
    for r in bad.head(limit).itertuples():
        why = next((v for v in (getattr(r, "invalid_reason", None), r.message) if isinstance(v, str) and v), "")
        out.append(f"  invalid_path: {r.label} on {r.scenario} seed {r.seed}: {why[:300]}")
    if len(bad) > limit:
        out.append(f"  ... and {len(bad) - limit} more invalid_path runs (runs.csv)")
    return out


def summary_markdown(run: RunData) -> str:
    """summary.md: context, one table per problem, and the runs that did not succeed."""
    summary = _summary_of(run)
    meta = run.meta
    suite = meta.get("suite", {})
    mach = meta.get("machine", {})
    out = [f"# liftbench run `{suite.get('name', run.dir.name)}`", ""]
    if suite.get("description"):
        out += [suite["description"], ""]
    note = _incomplete_note(run)
    if note:
        out += [f"**{note}**", ""]
    git = mach.get("git") or {}
    out += [
        f"- runs: {len(run.runs)}; started {meta.get('start_time', '?')}, finished {meta.get('end_time', '?')}",
        f"- machine: {mach.get('cpu_model', '?')}, {mach.get('usable_cores', '?')} cores, "
        f"{_g((mach.get('ram_MB') or math.nan) / 1024, 3)} GB RAM, {mach.get('os', '?')}; jobs {meta.get('jobs', '?')}",
        f"- liftbench {mach.get('liftbench_version', '?')}"
        + (f", git {git.get('commit', '')[:10]}{' (dirty)' if git.get('dirty') else ''}" if git else ""),
        f"- time limit {_g(suite.get('time_limit_s'))} s per run (entries may differ), grace "
        f"{_g(suite.get('grace_s'))} s, memory limit {_g(suite.get('memory_limit_MB'))} MB",
        "",
        "Success = status `exact` and a valid path. Medians over successful runs with a 95 % "
        "order-statistic interval (shown when defined: at least 6 successes, or all equal); success rate with a "
        "Wilson 95 % interval. `gap_to_continuous_optimum`: median of static_cost / (the problem's continuous "
        "optimum, optima.csv) - 1; `gap_to_best`: median of static_cost / (best static cost any planner found on "
        "this problem) - 1; `gap_to_lattice_optimum`: the same relative to dijkstra at its finest resolution "
        "(negative when a continuous planner beats the lattice). Units: time s, static cost (N·m)²·rad, "
        "dynamic cost (N·m)²·s, memory MB.",
    ]
    for title, rows in _blocks(summary):
        headers, body = _table_rows(rows, wide=True)
        best = rows["best_static_cost"].iloc[0]
        lat = rows["lattice_optimum_static_cost"].iloc[0]
        out += ["", f"## {title}", "", f"best static cost {_g(best, 6)}; lattice optimum {_g(lat, 6)}", "",
                _md_table(headers, body)]
        note = _no_ci_note(rows, CI_QUANTITIES)
        if note:
            out += ["", note]
    fails = run.runs[~success_mask(run.runs)]
    if len(fails):
        out += ["", "## Runs that did not succeed", "",
                _md_table(["run_id", "status", "message"],
                          [[r.run_id, r.status, (r.message or "")[:300]] for r in fails.itertuples()])]
    return "\n".join(out) + "\n"


def write_summary_md(run_dir: Path | str, run: RunData | None = None) -> Path:
    """Write ``summary.md`` into the run directory; returns its path."""
    run_dir = Path(run_dir)
    run = run or load_run(run_dir)
    path = run_dir / "summary.md"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(summary_markdown(run), encoding="utf-8")
    tmp.replace(path)
    return path


# ---------------------------------------------------------------- the command

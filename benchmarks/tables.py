"""The one declaration of the benchmark tables' columns, and their typed reading and writing.

Four tables live in a run directory:

- ``runs.csv``: one row per run; columns :data:`RUNS_COLUMNS` = the run fields
  (:data:`RUN_FIELDS`), every metric of the evaluator (``benchmarks.metrics.METRICS``),
  then the planner's own figures (:data:`PLANNER_STATS`) and where the run executed.
- ``progress.csv``: anytime planners' best cost over time, :data:`PROGRESS_COLUMNS`.
- ``summary.csv``: per scenario x sweep point x label, :data:`SUMMARY_COLUMNS`.
- ``optima.csv``: per problem (scenario x scenario sweep point), the continuous optimum's
  estimate (:mod:`benchmarks.optimum`), :data:`OPTIMA_COLUMNS`.

Each column is ``name -> Column(dtype, unit, description)``; the dtype is a pandas dtype
string (``"str"``, ``"float64"``, ``"Int64"``, ``"boolean"``). Tables are written with a
fixed column order through :func:`format_value` (empty field = missing, ``inf`` kept) and
read back with :func:`read_table`, which refuses a file whose columns or values do not
match the declaration. ``str`` columns named ``sweep``, ``options``, ``stats``,
``statuses`` and the per-joint metrics hold JSON.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

from benchmarks.errors import LiftbenchError
from benchmarks.metrics import METRICS


class Column(NamedTuple):
    dtype: str
    unit: str
    description: str


class TableError(LiftbenchError, ValueError):
    """A table file that does not match its declared columns and dtypes."""


RUN_FIELDS: dict[str, Column] = {
    "run_id": Column("str", "", "deterministic id of the run from scenario, label, seed and sweep point "
                                "(also its paths/ file name)"),
    "run_index": Column("Int64", "", "position of the run in the expanded suite (the table's order)"),
    "suite": Column("str", "", "suite name"),
    "scenario": Column("str", "", "scenario name"),
    "family": Column("str", "", "the family the scenario was generated from (empty for a scenario file)"),
    "sweep": Column("str", "", "JSON object of the sweep values applied to this run ({} without a sweep)"),
    "label": Column("str", "", "planner entry label from the suite (e.g. dijkstra@5deg)"),
    "planner": Column("str", "", "registered planner name"),
    "options": Column("str", "", "JSON object of the planner's full options, sweep values applied"),
    "seed": Column("Int64", "", "random seed given to the planner (Budget.seed)"),
    "time_limit_s": Column("float64", "s", "the planner's time budget (Budget.time_limit_s)"),
    "max_iterations": Column("Int64", "", "the planner's iteration cap (Budget.max_iterations; empty: none)"),
    "status": Column("str", "", "exact, approximate, failed, timeout, invalid_start, invalid_goal "
                                "(the planner's PlanStatus), or error, crashed, memory_exceeded, invalid_path (the "
                                "runner's; invalid_path: the planner said exact/approximate but its path fails the "
                                "certified check)"),
    "message": Column("str", "", "why, when the status is not exact (one line)"),
    "time_s": Column("float64", "s", "wall time of planner.plan() (planning only; empty if the worker was killed)"),
    "cpu_s": Column("float64", "s", "CPU time of the worker process during planner.plan()"),
    "peak_rss_MB": Column("float64", "MB", "peak resident memory of the worker process during planning"),
    "eval_time_s": Column("float64", "s", "wall time of the evaluator on this plan (not part of time_s)"),
    "planner_cost": Column("float64", "planner-defined", "the planner's own objective value (not compared)"),
    "n_waypoints": Column("Int64", "", "number of waypoints of the returned path"),
}

METRIC_COLUMNS: dict[str, Column] = {name: Column(*spec) for name, spec in METRICS.items()}

# Planner figures copied out of Plan.stats into their own columns (missing -> empty); every
# stat, these included, is also kept in the JSON column ``stats``.
PLANNER_STATS: dict[str, Column] = {
    "expanded": Column("Int64", "", "lattice nodes expanded (grid planners)"),
    "generated": Column("Int64", "", "lattice nodes generated / pushed (grid planners)"),
    "reopened": Column("Int64", "", "closed nodes re-opened on a cheaper cost (grid planners)"),
    "lattice_nodes": Column("Int64", "", "nodes in the lattice (grid planners)"),
    "iterations": Column("Int64", "", "iterations (sampling planners, NLP solver)"),
    "vertices": Column("Int64", "", "vertices in the planner's graph (sampling planners)"),
    "build_time_s": Column("float64", "s", "lattice construction time inside the planning call (grid planners)"),
    "search_time_s": Column("float64", "s", "search time inside the planning call (grid planners)"),
    "solve_time_s": Column("float64", "s", "the planner's own solve time (Plan.stats)"),
}

TAIL_FIELDS: dict[str, Column] = {
    "stats": Column("str", "", "JSON object of all of the planner's stats (Plan.stats)"),
    "worker": Column("str", "", "host:pid of the worker process that ran it"),
    "finished_at": Column("str", "", "UTC time the run finished, ISO 8601"),
}


def _merge(*parts: Mapping[str, Column]) -> dict[str, Column]:
    out: dict[str, Column] = {}
    for part in parts:
        clash = set(out) & set(part)
        if clash:
            raise RuntimeError(f"column name(s) declared twice: {sorted(clash)}")
        out.update(part)
    return out


RUNS_COLUMNS: dict[str, Column] = _merge(RUN_FIELDS, METRIC_COLUMNS, PLANNER_STATS, TAIL_FIELDS)

# Columns that change from one execution of the same run to the next (times, memory, where).
NONDETERMINISTIC_COLUMNS: frozenset[str] = frozenset(
    {"time_s", "cpu_s", "peak_rss_MB", "eval_time_s", "build_time_s", "search_time_s", "solve_time_s", "stats",
     "worker", "finished_at"}
)

PROGRESS_COLUMNS: dict[str, Column] = {
    "run_id": Column("str", "", "run id (see runs.csv)"),
    "time_s": Column("float64", "s", "seconds since the planner started"),
    "best_cost": Column("float64", "planner-defined", "best cost found so far (the planner's own objective)"),
}

# quantities whose median and 95 % CI the summary gives (over successful runs)
SUMMARY_QUANTITIES: tuple[str, ...] = tuple(
    q for q in ("time_s", "peak_rss_MB", "static_cost", "static_cost_smoothed", "dynamic_cost_N2m2s",
                "min_duration_s")
    if q in RUNS_COLUMNS
)


def _summary_columns() -> dict[str, Column]:
    cols: dict[str, Column] = {
        "scenario": Column("str", "", "scenario name"),
        "sweep": Column("str", "", "JSON object of the sweep point"),
        "label": Column("str", "", "planner entry label"),
        "planner": Column("str", "", "planner name"),
        "runs": Column("Int64", "", "runs in this group (seeds)"),
        "successes": Column("Int64", "", "runs with status exact and a valid path"),
        "success_rate": Column("float64", "", "successes / runs"),
        "success_rate_ci_lo": Column("float64", "", "Wilson 95 % interval, low end"),
        "success_rate_ci_hi": Column("float64", "", "Wilson 95 % interval, high end"),
        "statuses": Column("str", "", "JSON object: status -> number of runs"),
    }
    for q in SUMMARY_QUANTITIES:
        unit = RUNS_COLUMNS[q].unit
        cols[f"{q}_median"] = Column("float64", unit, f"median of {q} over successful runs")
        cols[f"{q}_ci_lo"] = Column("float64", unit, f"95 % CI of the median of {q}, low (order statistic)")
        cols[f"{q}_ci_hi"] = Column("float64", unit, f"95 % CI of the median of {q}, high (order statistic)")
    cols["feasible_at_T_share"] = Column("float64", "", "share of successful runs whose executed path has a "
                                                        "timing of duration T within every limit (feasible_at_T)")
    cols["timing_verified_share"] = Column("float64", "", "share of successful runs with timing_verified")
    unit = RUNS_COLUMNS["static_cost"].unit if "static_cost" in RUNS_COLUMNS else ""
    cols.update({
        "best_static_cost": Column("float64", unit, "lowest static_cost of any successful run of any planner "
                                                    "on this problem (scenario and scenario sweep values)"),
        "gap_to_best": Column("float64", "", "median over successful runs of static_cost / best_static_cost - 1"),
        "lattice_optimum_static_cost": Column("float64", unit, "static_cost of the dijkstra run at the finest "
                                                               "resolution on this problem (empty if none)"),
        "gap_to_lattice_optimum": Column("float64", "", "median over successful runs of static_cost / "
                                                        "lattice_optimum_static_cost - 1 (negative: better "
                                                        "than the lattice allows)"),
        "continuous_optimum_static_cost": Column("float64", unit, "estimate of the continuous optimum of the "
                                                                  "static objective (optima.csv; empty if none)"),
        "gap_to_continuous_optimum": Column("float64", "", "median over successful runs of static_cost / "
                                                           "continuous_optimum_static_cost - 1: the headline of "
                                                           "path optimality"),
    })
    return cols


def _optima_columns() -> dict[str, Column]:
    unit = RUNS_COLUMNS["static_cost"].unit if "static_cost" in RUNS_COLUMNS else ""
    return {
        "scenario": Column("str", "", "scenario name"),
        "sweep": Column("str", "", "JSON object of the scenario fields of the sweep point"),
        "problem": Column("str", "", "problem key: scenario and its scenario sweep values"),
        "resolutions_deg": Column("str", "deg", "JSON list: fast marching grid spacings, coarsest first"),
        "fmm_values": Column("str", unit, "JSON list: fast marching value function at the start on each grid"),
        "fmm_path_costs": Column("str", unit, "JSON list: exact static cost of fast marching's path on each grid"),
        "fmm_estimate": Column("float64", unit, "Richardson extrapolation of fmm_values (cross-check)"),
        "fmm_error_bar": Column("float64", unit, "its grid convergence index"),
        "polish_intervals": Column("str", "", "JSON list: collocation N of the polish family"),
        "polish_costs": Column("str", unit, "JSON list: exact static cost of each polished (verified) path"),
        "method": Column("str", "", "family of the headline estimate: collocation or fast_marching"),
        "observed_order": Column("float64", "", "observed convergence order p of that family (empty: not monotone)"),
        "continuous_optimum_static_cost": Column("float64", unit, "Richardson extrapolation of that family"),
        "error_bar": Column("float64", unit, "half-width of the band: grid convergence index 1.25 |x3 - x2| / "
                                             "(r^p - 1), widened to the best verified path if that is lower"),
        "error_bar_rel": Column("float64", "", "error_bar / continuous_optimum_static_cost"),
        "best_path_static_cost": Column("float64", unit, "exact static cost of the best verified path known "
                                                         "(an upper bound of the optimum)"),
        "best_path_source": Column("str", "", "which path that is"),
        "seconds": Column("float64", "s", "wall time of the estimate"),
        "note": Column("str", "", "fallbacks, non-monotone convergence, widened bar"),
    }


OPTIMA_COLUMNS: dict[str, Column] = _optima_columns()


SUMMARY_COLUMNS: dict[str, Column] = _summary_columns()

# parameters.csv of `liftbench generate` (and family_parameters.csv of a family run): one row per
# generated scenario (benchmarks.families)
FAMILY_PARAMS_COLUMNS: dict[str, Column] = {
    "name": Column("str", "", "scenario name, <family>/<index> (its file: <family>-<index>.toml)"),
    "family": Column("str", "", "family name"),
    "seed": Column("Int64", "", "the generation's seed"),
    "index": Column("Int64", "", "the scenario's index i (its generator is seeded with SeedSequence([seed, i]))"),
    "attempts": Column("Int64", "", "draws used for this scenario (1 = the first draw was kept)"),
    "rejections": Column("str", "", "JSON object: reason -> rejected draws before the kept one"),
    "n_links": Column("Int64", "", "number of links"),
    "lengths_m": Column("str", "m", "JSON list of link lengths"),
    "masses_kg": Column("str", "kg", "JSON list of link masses"),
    "payload_kg": Column("float64", "kg", "payload at the tip"),
    "gravity_mps2": Column("float64", "m/s^2", "gravity"),
    "link_radius_m": Column("float64", "m", "half-thickness of the links"),
    "torque_fraction": Column("str", "", "JSON list: torque limit / worst static torque, per joint"),
    "torque_max_Nm": Column("str", "N·m", "JSON list of joint torque limits"),
    "velocity_max_radps": Column("str", "rad/s", "JSON list of joint speed limits (null: none)"),
    "acceleration_max_radps2": Column("str", "rad/s^2", "JSON list of joint acceleration limits (null: none)"),
    "duration_s": Column("float64", "s", "duration T"),
    "start_deg": Column("str", "deg", "JSON list: start configuration"),
    "goal_deg": Column("str", "deg", "JSON list: goal configuration"),
    "start_tip_m": Column("str", "m", "JSON [x, y]: the tip at the start"),
    "goal_tip_m": Column("str", "m", "JSON [x, y]: the tip at the goal"),
    "n_obstacles": Column("Int64", "", "number of obstacles"),
    "obstacles": Column("str", "m", "JSON list of the obstacles as in the scenario file"),
    "straight_motion_valid": Column("boolean", "", "is the straight joint motion start -> goal valid?"),
    "check_static_cost": Column("float64", "(N·m)^2·rad", "static cost of the feasibility check's coarse "
                                                           "dijkstra path (an upper bound of the optimum)"),
}

# family_summary.csv: one row per family x planner entry (benchmarks.report.families)
FAMILY_SUMMARY_COLUMNS: dict[str, Column] = {
    "family": Column("str", "", "family (or '(scenarios)' for the suite's scenario files)"),
    "label": Column("str", "", "planner entry label"),
    "planner": Column("str", "", "planner name"),
    "problems": Column("Int64", "", "problems of the family this entry ran on"),
    "runs": Column("Int64", "", "runs (problems x seeds)"),
    "successes": Column("Int64", "", "runs with status exact and a valid path"),
    "success_rate": Column("float64", "", "successes / runs"),
    "success_rate_ci_lo": Column("float64", "", "Wilson 95 % interval, low end"),
    "success_rate_ci_hi": Column("float64", "", "Wilson 95 % interval, high end"),
    "solved_problems": Column("Int64", "", "problems where the entry's median cost over its seeds is finite"),
    "optimal_fraction": Column("float64", "", "fraction of the problems with a known best cost on which the "
                                              "entry's cost is the best known (relative tolerance 1e-6)"),
    "gap_to_best_median": Column("float64", "", "median over solved problems of cost / best known cost - 1"),
    "gap_to_best_q1": Column("float64", "", "25th percentile of the same"),
    "gap_to_best_q3": Column("float64", "", "75th percentile of the same"),
    "gap_to_continuous_optimum_median": Column("float64", "", "median over solved problems of cost / "
                                                              "continuous_optimum_static_cost - 1 (when known)"),
    "gap_to_continuous_optimum_q1": Column("float64", "", "25th percentile of the same"),
    "gap_to_continuous_optimum_q3": Column("float64", "", "75th percentile of the same"),
    "time_sgm_s": Column("float64", "s", "shifted geometric mean of time_s over problems (failures = the time "
                                         "limit), shift time_shift_s"),
    "time_sgm_ratio": Column("float64", "", "geometric mean over problems of (time + shift) / (best time on the "
                                            "problem + shift); 1 = fastest everywhere"),
    "cost_sgm_ratio": Column("float64", "", "geometric mean over problems with a known best cost of cost / best "
                                            "known cost, a failure counting as cost_failure_penalty"),
    "time_shift_s": Column("float64", "s", "the shift of the time means"),
    "cost_failure_penalty": Column("float64", "", "the cost ratio a failure counts as"),
}

# family_wins.csv: the win matrix, one row per family x ordered pair of planner entries
FAMILY_WINS_COLUMNS: dict[str, Column] = {
    "family": Column("str", "", "family"),
    "label": Column("str", "", "planner entry A"),
    "opponent": Column("str", "", "planner entry B"),
    "problems": Column("Int64", "", "problems both ran on"),
    "wins": Column("Int64", "", "problems where A is strictly better than B on cost (a success beats a failure)"),
    "ties": Column("Int64", "", "problems where both succeed with costs within a relative 1e-6"),
    "losses": Column("Int64", "", "problems where B is strictly better than A"),
    "both_failed": Column("Int64", "", "problems where neither succeeds (counted apart, not as ties)"),
    "win_rate": Column("float64", "", "wins / problems"),
    "tie_rate": Column("float64", "", "ties / problems"),
    "loss_rate": Column("float64", "", "losses / problems"),
}

TABLES: dict[str, dict[str, Column]] = {
    "runs.csv": RUNS_COLUMNS,
    "progress.csv": PROGRESS_COLUMNS,
    "summary.csv": SUMMARY_COLUMNS,
    "optima.csv": OPTIMA_COLUMNS,
}


# ---------------------------------------------------------------- values


def _missing(v: Any) -> bool:
    if v is None:
        return True
    pandas = sys.modules.get("pandas")  # pd.NA exists only once pandas is imported (imported lazily: 60 MB)
    if pandas is not None and v is pandas.NA:
        return True
    if isinstance(v, float | np.floating):
        return math.isnan(float(v))
    return False


def format_value(v: Any, dtype: str) -> str:
    """One CSV field: '' for missing, True/False, exact float repr (inf kept), one-line strings."""
    if _missing(v):
        return ""
    if dtype == "boolean":
        return "True" if bool(v) else "False"
    if dtype == "Int64":
        return str(int(v))
    if dtype == "float64":
        return repr(float(v))
    if not isinstance(v, str):
        v = json.dumps(to_jsonable(v), sort_keys=True)
    return " | ".join(v.splitlines()) if ("\n" in v or "\r" in v) else v


def to_jsonable(v: Any) -> Any:
    """numpy and other values -> plain JSON types (non-finite floats -> None)."""
    if isinstance(v, np.ndarray):
        return [to_jsonable(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, Mapping):
        return {str(k): to_jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [to_jsonable(x) for x in v]
    if isinstance(v, str | int | bool) or v is None:
        return v
    if hasattr(v, "value"):  # Enum
        return to_jsonable(v.value)
    return str(v)


def canonical_json(v: Any) -> str:
    """Compact JSON with sorted keys: equal values give equal strings."""
    return json.dumps(to_jsonable(v), sort_keys=True, separators=(",", ":"))


def _csv_line(values: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def format_row(row: Mapping[str, Any], columns: Mapping[str, Column]) -> str:
    """A row (dict) as one CSV line in the declared column order; unknown keys are an error."""
    extra = set(row) - set(columns)
    if extra:
        raise TableError(f"row has undeclared column(s): {', '.join(sorted(extra))}")
    return _csv_line([format_value(row.get(name), col.dtype) for name, col in columns.items()])


# ---------------------------------------------------------------- writing


def append_rows(path: Path, columns: Mapping[str, Column], rows: Iterable[Mapping[str, Any]]) -> None:
    """Append rows to a CSV file (header first if the file is new), then flush and fsync.

    A row is on disk when this returns: a kill or a power cut afterwards loses nothing.
    """
    path = Path(path)
    text = "".join(format_row(r, columns) for r in rows)
    new = not path.exists() or path.stat().st_size == 0
    if new:
        text = _csv_line(list(columns)) + text
    if not text:
        return
    with open(path, "a", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def write_table(path: Path, columns: Mapping[str, Column], rows: pd.DataFrame | Iterable[Mapping[str, Any]]) -> None:
    """Write a whole table atomically (temporary file, fsync, rename)."""
    import pandas as pd
    path = Path(path)
    if isinstance(rows, pd.DataFrame):
        missing = [c for c in columns if c not in rows.columns]
        if missing:
            raise TableError(f"{path.name}: frame lacks column(s) {', '.join(missing)}")
        records = rows[list(columns)].to_dict("records")
    else:
        records = list(rows)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(_csv_line(list(columns)))
        for r in records:
            fh.write(format_row(r, columns))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def repair_tail(path: Path) -> bool:
    """Cut a partly written last line (a kill mid-write); True if something was cut."""
    path = Path(path)
    if not path.exists():
        return False
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return False
    cut = data.rfind(b"\n") + 1
    with open(path, "r+b") as fh:
        fh.truncate(cut)
        fh.flush()
        os.fsync(fh.fileno())
    return True


# ---------------------------------------------------------------- reading


def empty_frame(columns: Mapping[str, Column]) -> pd.DataFrame:
    """A frame with the declared columns and dtypes and no rows."""
    import pandas as pd
    return pd.DataFrame({name: pd.Series([], dtype=col.dtype) for name, col in columns.items()})


def read_table(path: Path, columns: Mapping[str, Column] | None = None,
               only: Iterable[str] | None = None) -> pd.DataFrame:
    """Read a table written by this module and check it against its declaration.

    Args:
        path: the CSV file; its name selects the declaration when ``columns`` is None.
        columns: the declared columns (default: :data:`TABLES` by file name).
        only: read just these declared columns; the file must have them (in any order) and
            may have others (a table written by an older or newer liftbench, e.g. for
            ``liftbench compare``).

    Raises:
        TableError: naming the file and the column when the header differs from the
            declaration or a value does not parse as its column's dtype.
    """
    import pandas as pd

    path = Path(path)
    if columns is None:
        if path.name not in TABLES:
            raise TableError(f"{path}: no declared schema for a file of this name")
        columns = TABLES[path.name]
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            header = next(csv.reader(fh), None)
    except OSError as exc:
        raise TableError(f"{path}: cannot read: {exc}") from None
    if header is None:
        raise TableError(f"{path}: empty file (no header)")
    if only is not None:
        wanted = list(dict.fromkeys(only))
        undeclared = [c for c in wanted if c not in columns]
        if undeclared:
            raise TableError(f"{path}: no declared column(s) {', '.join(undeclared)}")
        missing = [c for c in wanted if c not in header]
        if missing:
            raise TableError(f"{path}: lacks column(s) {', '.join(missing)}")
        columns = {c: columns[c] for c in wanted}
    elif header != list(columns):
        missing = [c for c in columns if c not in header]
        extra = [c for c in header if c not in columns]
        what = []
        if missing:
            what.append(f"missing {', '.join(missing)}")
        if extra:
            what.append(f"undeclared {', '.join(extra)}")
        if not what:
            what.append("columns in another order")
        raise TableError(f"{path}: columns differ from the declared schema: {'; '.join(what)}")
    na = {name: [""] for name, col in columns.items() if col.dtype != "str"}
    raw = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=na,
                      usecols=None if only is None else list(columns))
    out = {}
    for name, col in columns.items():
        s = raw[name]
        try:
            if col.dtype == "str":
                out[name] = s.astype("str")
            elif col.dtype == "boolean":
                low = s.str.lower()
                bad = s.notna() & ~low.isin(["true", "false"])
                if bad.any():
                    raise ValueError(f"not a boolean: {s[bad].iloc[0]!r}")
                out[name] = low.map({"true": True, "false": False}).astype("boolean")
            elif col.dtype == "Int64":
                out[name] = pd.to_numeric(s, errors="raise").astype("Int64")
            else:
                out[name] = pd.to_numeric(s, errors="raise").astype(col.dtype)
        except (ValueError, TypeError) as exc:
            raise TableError(f"{path}: column '{name}' ({col.dtype}): {exc}") from None
    return pd.DataFrame(out, index=raw.index)


def check_run_dir(run_dir: Path, require_summary: bool = False) -> dict[str, pd.DataFrame]:
    """Read back every table of a run directory, checked against the declarations.

    Returns:
        file name -> frame for the tables present (runs.csv is required).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "runs.csv").exists():
        raise TableError(f"{run_dir}: no runs.csv (not a liftbench run directory?)")
    out = {}
    for name, cols in TABLES.items():
        p = run_dir / name
        if p.exists():
            out[name] = read_table(p, cols)
        elif name == "summary.csv" and require_summary:
            raise TableError(f"{run_dir}: no summary.csv (run not finished? use --resume)")
    if "progress.csv" not in out:
        out["progress.csv"] = empty_frame(PROGRESS_COLUMNS)
    return out


def sweep_frame(runs: pd.DataFrame) -> pd.DataFrame:
    """The ``sweep`` JSON column expanded into one column per sweep field (missing where not applied)."""
    import pandas as pd
    parsed = [json.loads(s) if isinstance(s, str) and s else {} for s in runs["sweep"]]
    keys: list[str] = []
    for d in parsed:
        keys.extend(k for k in d if k not in keys)
    return pd.DataFrame({k: [d.get(k) for d in parsed] for k in keys}, index=runs.index)


def columns_markdown(columns: Mapping[str, Column]) -> str:
    """A markdown table documenting columns (for the README)."""
    lines = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    for name, c in columns.items():
        lines.append(f"| `{name}` | {c.dtype} | {c.unit} | {c.description} |")
    return "\n".join(lines)

"""A run directory as OMPL benchmark logs, and through OMPL's own parser as a Planner Arena database.

OMPL's parser (``ompl_benchmark_statistics``, ``ompl.tools.readBenchmarkLog``) reads one
experiment per log file, so a run becomes one log per *experiment*:

- experiment = scenario x scenario sweep point (e.g. ``payload_kg``), named
  ``<scenario>`` or ``<scenario>:<field>=<value>,...`` (no spaces: the parser keeps the last
  token of the ``Experiment`` line); the sweep values are experiment properties. A planner-option
  sweep field (e.g. ``resolution_deg``) is part of the experiment too when every run of that
  scenario point has it (a resolution-sweep suite of grid planners); otherwise (an option only some
  entries have) it is appended to the planner's name, ``dijkstra@5deg [resolution_deg=2]``, so that
  Planner Arena, which groups runs by planner name, keeps the configurations apart.
- one planner block per label, its options as the block's common properties;
- run properties: ``time REAL`` (planning wall time, s; for a run the runner killed at its budget,
  the time limit), ``solved BOOLEAN`` (status exact or approximate, as OMPL means it),
  ``approximate solution BOOLEAN``, ``correct solution BOOLEAN`` (the evaluator's ``valid``),
  ``status ENUM`` (liftbench's statuses, :data:`STATUS_ENUM`), ``seed``, ``memory REAL`` (MB),
  ``cpu time REAL``, the evaluator's metrics (``static cost``, ``dynamic cost``, ``path length``,
  ``min duration``, ... :data:`METRIC_PROPERTIES`) and the planner's figures
  (``expanded nodes``, ``lattice nodes``, ``iterations``, ...);
- progress properties ``time REAL`` and ``best cost REAL`` for the runs of anytime planners, from
  ``progress.csv`` sampled the way OMPL's benchmark samples progress: at regular times, here
  :data:`PROGRESS_SAMPLES` per run, t_k = k T / N (k = 1..N, T = the run's planning time or its last
  progress time if later), the best cost found up to t_k (``inf``, i.e. NULL, before the first
  solution), and the experiment's properties repeated on each sample (see :func:`format_experiment`).
  Planner Arena's Progress tab smooths these points (loess, span 0.1); the planners' own
  improvement events alone are too few and too unevenly spread for it (with two or three events
  per run its loess fit fails and the tab never draws).

The format rules (trailing ``"; "``, booleans 1/0, ``inf``/``nan`` for NULL, property names of
letters, digits and spaces) are those OMPL's parser needs; they are checked by running it in the
tests.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.errors import LiftbenchError
from benchmarks.report.summary import is_scenario_field

# liftbench's statuses (the planners' PlanStatus values, then the runner's), in enum order
STATUS_ENUM: tuple[str, ...] = (
    "exact",
    "approximate",
    "failed",
    "timeout",
    "invalid_start",
    "invalid_goal",
    "error",
    "crashed",
    "memory_exceeded",
    "invalid_path",
)

# runs.csv metric column -> OMPL run property (name, type)
METRIC_PROPERTIES: dict[str, tuple[str, str]] = {
    "static_cost": ("static cost", "REAL"),
    "static_cost_smoothed": ("static cost smoothed", "REAL"),
    "dynamic_cost_N2m2s": ("dynamic cost", "REAL"),
    "dynamic_duration_s": ("dynamic duration", "REAL"),
    "feasible_at_T": ("feasible at T", "BOOLEAN"),
    "ruler_dynamic_cost_N2m2s": ("ruler dynamic cost", "REAL"),
    "minjerk_dynamic_cost_N2m2s": ("minjerk dynamic cost", "REAL"),
    "min_duration_s": ("min duration", "REAL"),
    "timing_verified": ("timing verified", "BOOLEAN"),
    "joint_path_length_rad": ("path length", "REAL"),
    "tip_path_length_m": ("tip path length", "REAL"),
    "jerk_integral_rad2ps5": ("jerk integral", "REAL"),
    "static_torque_margin": ("static torque margin", "REAL"),
    "dynamic_torque_margin": ("dynamic torque margin", "REAL"),
    "min_clearance_m": ("clearance", "REAL"),
    "optimality_gap": ("optimality gap", "REAL"),
    "planner_cost": ("planner cost", "REAL"),
    "n_waypoints": ("waypoints", "INTEGER"),
    "eval_time_s": ("evaluation time", "REAL"),
}
# runs.csv planner-stat column -> OMPL run property
STAT_PROPERTIES: dict[str, tuple[str, str]] = {
    "expanded": ("expanded nodes", "INTEGER"),
    "generated": ("generated nodes", "INTEGER"),
    "reopened": ("reopened nodes", "INTEGER"),
    "lattice_nodes": ("lattice nodes", "INTEGER"),
    "iterations": ("iterations", "INTEGER"),
}
# numeric entries of the JSON ``stats`` column worth a property when a planner reports them
EXTRA_STATS: dict[str, tuple[str, str]] = {
    "graph_states": ("graph states", "INTEGER"),
    "graph_motions": ("graph motions", "INTEGER"),
    "build_time_s": ("lattice build time", "REAL"),
    "search_time_s": ("search time", "REAL"),
}
# per-joint JSON list metrics -> property prefix (one property per joint: "peak static torque 1", ...)
JOINT_PROPERTIES: dict[str, str] = {
    "peak_static_torque_Nm": "peak static torque",
    "peak_dynamic_torque_Nm": "peak dynamic torque",
}
SOLVED = ("exact", "approximate")


@dataclass
class Experiment:
    """One OMPL experiment: the runs of one scenario x sweep point.

    Attributes:
        name: experiment name (no spaces).
        scenario: scenario name.
        properties: sweep field -> value (experiment properties).
        runs: the rows of runs.csv in it.
    """

    name: str
    scenario: str
    properties: dict[str, Any]
    runs: pd.DataFrame


def _prop_name(key: str) -> str:
    """A sweep field as an experiment-property / SQL column name (letters, digits, underscores)."""
    s = re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")
    return s if s and not s[0].isdigit() else f"p_{s}"


def _value_text(v: Any) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return json.dumps(v) if not isinstance(v, str) else v


def _point_text(point: dict[str, Any]) -> str:
    return ",".join(f"{k}={_value_text(v)}" for k, v in point.items()).replace(" ", "")


def read_run_dir(run_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Any]]:
    """runs.csv, progress.csv (checked against their declarations) and meta.json ({} when absent)."""
    from benchmarks.tables import check_run_dir

    run_dir = Path(run_dir)
    tables = check_run_dir(run_dir)
    meta: dict[str, Any] = {}
    mp = run_dir / "meta.json"
    if mp.exists():
        try:
            meta = json.loads(mp.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise LiftbenchError(f"{mp}: cannot read: {exc}") from exc
    return tables["runs.csv"], tables["progress.csv"], meta


def experiments(runs: pd.DataFrame) -> list[Experiment]:
    """Split runs into OMPL experiments (see the module docstring), in table order."""
    sweeps = [json.loads(s) if isinstance(s, str) and s else {} for s in runs["sweep"]]
    scen_fields = {k for d in sweeps for k in d if is_scenario_field(k)}
    runs = runs.assign(_sweep=sweeps, _order=range(len(runs)))
    out: list[Experiment] = []
    groups: dict[tuple[str, str], list[int]] = {}
    for i, (scen, d) in enumerate(zip(runs["scenario"], sweeps, strict=True)):
        spoint = {k: d[k] for k in d if k in scen_fields}
        groups.setdefault((scen, json.dumps(spoint, sort_keys=True)), []).append(i)
    for (scen, sp), idx in groups.items():
        spoint = json.loads(sp)
        sub = runs.iloc[idx]
        option_keys = [k for k in dict.fromkeys(k for d in sub["_sweep"] for k in d) if k not in scen_fields]
        shared = [k for k in option_keys if all(k in d for d in sub["_sweep"])]
        # split further by the option fields every run of this scenario point has
        by_opt: dict[str, list[int]] = {}
        for j, d in zip(idx, sub["_sweep"], strict=True):
            by_opt.setdefault(json.dumps({k: d[k] for k in shared}, sort_keys=True), []).append(j)
        for op, jdx in by_opt.items():
            point = {**spoint, **json.loads(op)}
            part = runs.iloc[jdx]
            name = scen if not point else f"{scen}:{_point_text(point)}"
            out.append(
                Experiment(
                    name=name.replace(" ", "_"),
                    scenario=scen,
                    properties=point,
                    runs=part.drop(columns=["_sweep", "_order"]),
                )
            )
    return out


def _planner_key(label: str, d: dict[str, Any], point: dict[str, Any]) -> str:
    rest = {k: d[k] for k in d if k not in point}
    return label if not rest else f"{label} [{_point_text(rest)}]"


def _fmt(v: Any, typ: str) -> str:
    """One run value: '' (NULL) for missing, 1/0 for booleans, 'inf' for +inf (NULL), never '-inf'."""
    if v is None or v is pd.NA:
        return ""
    if typ == "BOOLEAN":
        return "1" if bool(v) else "0"
    if isinstance(v, str):
        return v.replace(";", ",").replace("\n", " ")
    try:
        x = float(v)
    except (TypeError, ValueError):
        return ""
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else ""
    if typ == "INTEGER":
        return str(round(x))
    return repr(x)


def _joint_values(cell: Any) -> list[float]:
    if not isinstance(cell, str) or not cell:
        return []
    try:
        v = json.loads(cell)
    except json.JSONDecodeError:
        return []
    return [float("nan") if x is None else float(x) for x in v] if isinstance(v, list) else []


def _run_properties(runs: pd.DataFrame) -> list[tuple[str, str, Any]]:
    """(property name, type, getter(row) -> value) for the columns present in runs."""
    props: list[tuple[str, str, Any]] = [
        ("time", "REAL", _time_of),
        ("solved", "BOOLEAN", lambda r: r["status"] in SOLVED),
        ("approximate solution", "BOOLEAN", lambda r: r["status"] == "approximate"),
        ("status", "ENUM", lambda r: STATUS_ENUM.index(r["status"]) if r["status"] in STATUS_ENUM else None),
        ("seed", "INTEGER", lambda r: r["seed"]),
    ]
    if "valid" in runs:
        props.insert(
            3,
            ("correct solution", "BOOLEAN", lambda r: bool(r["valid"]) if not pd.isna(r["valid"]) else None),
        )
    for col, (name, typ) in (("peak_rss_MB", ("memory", "REAL")), ("cpu_s", ("cpu time", "REAL"))):
        if col in runs:
            props.append((name, typ, lambda r, c=col: r[c]))
    for col, (name, typ) in {**METRIC_PROPERTIES, **STAT_PROPERTIES}.items():
        if col in runs and runs[col].notna().any():
            props.append((name, typ, lambda r, c=col: r[c]))
    for col, prefix in JOINT_PROPERTIES.items():
        if col in runs:
            n = max((len(_joint_values(c)) for c in runs[col]), default=0)
            for j in range(n):
                props.append(
                    (
                        f"{prefix} {j + 1}",
                        "REAL",
                        lambda r, c=col, j=j: (_joint_values(r[c]) + [None] * (j + 1))[j],
                    )
                )
    if "stats" in runs:
        parsed = [_stats(s) for s in runs["stats"]]
        for key, (name, typ) in EXTRA_STATS.items():
            if any(key in d for d in parsed) and not any(p[0] == name for p in props):
                props.append((name, typ, lambda r, k=key: _stats(r["stats"]).get(k)))
    return props


def _stats(cell: Any) -> dict[str, Any]:
    if not isinstance(cell, str) or not cell:
        return {}
    try:
        d = json.loads(cell)
    except json.JSONDecodeError:
        return {}
    return d if isinstance(d, dict) else {}


def _time_of(r: pd.Series) -> float | None:
    t = r.get("time_s")
    if t is not None and not pd.isna(t):
        return float(t)
    if r["status"] in ("timeout", "memory_exceeded", "crashed") and not pd.isna(r.get("time_limit_s")):
        return float(r["time_limit_s"])  # killed by the runner: it used its whole budget
    return None


PROGRESS_SAMPLES = 100


def progress_samples(
    samples: pd.DataFrame, run_time_s: float | None, n: int = PROGRESS_SAMPLES
) -> list[tuple[float, float]]:
    """A run's progress as OMPL records it: (t_k, best cost up to t_k) at t_k = k T / n, k = 1..n.

    Args:
        samples: progress.csv rows of one run (``time_s``, ``best_cost``).
        run_time_s: the run's planning time (T is the larger of it and the last sample's time).
        n: samples per run.

    Returns:
        n (time s, cost) pairs with distinct increasing times; cost inf before the first solution.
    """
    t = samples["time_s"].to_numpy(dtype=float)
    c = samples["best_cost"].to_numpy(dtype=float)
    ok = np.isfinite(t)
    t, c = t[ok], np.where(np.isfinite(c[ok]), c[ok], np.inf)
    if not len(t):
        return []
    order = np.argsort(t, kind="stable")
    t, c = t[order], np.minimum.accumulate(c[order])
    T = max(float(t[-1]), float(run_time_s) if run_time_s is not None and np.isfinite(run_time_s) else 0.0)
    if not T > 0:
        return []
    grid = T * np.arange(1, n + 1) / n
    idx = np.searchsorted(t, grid, side="right") - 1
    vals = np.where(idx >= 0, c[np.clip(idx, 0, None)], np.inf)
    return [(float(a), float(b)) for a, b in zip(grid, vals, strict=True)]


def _progress_line(pairs: list[tuple[float, float]], extra: Sequence[str] = ()) -> str:
    """``t,c,;t,c,;`` (the parser's layout: a comma after every value, a semicolon after every sample),
    each sample followed by the ``extra`` values (the experiment's properties; see :func:`format_experiment`).
    """
    tail = "".join(f"{x.replace(',', ' ').replace(';', ' ')}," for x in extra)
    return "".join(f"{_fmt(t, 'REAL')},{_fmt(c, 'REAL')},{tail};" for t, c in pairs)


def _prop_type(v: Any) -> str:
    return "REAL" if isinstance(v, int | float | np.number) and not isinstance(v, bool) else "VARCHAR(256)"


def _meta_get(meta: dict[str, Any], *keys: str) -> Any:
    """First value found for any of keys, searching meta.json's nested dicts."""
    stack = [meta]
    while stack:
        d = stack.pop(0)
        for k in keys:
            if k in d and d[k] not in (None, ""):
                return d[k]
        stack.extend(v for v in d.values() if isinstance(v, dict))
    return None


def _setup_text(exp: Experiment, meta: dict[str, Any]) -> str:
    lines = [f"liftbench benchmark: scenario {exp.scenario}"]
    if exp.properties:
        lines.append(
            "sweep point: " + ", ".join(f"{k} = {_value_text(v)}" for k, v in exp.properties.items())
        )
    suite = meta.get("suite")
    suite = suite.get("name") if isinstance(suite, dict) else suite
    if suite:
        lines.append(f"suite: {suite}")
    try:
        from benchmarks.scenarios import load_scenario

        scen_props = {k: v for k, v in exp.properties.items() if is_scenario_field(k)}
        lines.append(load_scenario(exp.scenario, overrides=scen_props or None).describe())
    except Exception:  # a scenario file that moved: the log still has the name and the point
        pass
    text = "\n".join(lines)
    return "\n".join(ln for ln in text.splitlines() if not ln.startswith(("<<<|", "|>>>")))


def format_experiment(exp: Experiment, progress: pd.DataFrame, meta: dict[str, Any]) -> str:
    """The OMPL benchmark log text of one experiment.

    The experiment's properties (sweep values) are also repeated as progress properties on every
    progress sample: Planner Arena 1.0.1's Progress tab filters the progress table by each problem
    parameter it shows, and fails ("unable to find column") unless the progress table has that
    column.
    """
    runs = exp.runs
    version = _meta_get(meta, "liftbench_version") or _installed_version()
    host = str(_meta_get(meta, "host", "hostname") or socket.gethostname()).split()[0] or "localhost"
    started = _meta_get(meta, "started_at", "start_time", "started") or datetime.now(UTC).isoformat()
    cpu = _meta_get(meta, "cpu_model")
    seeds = [int(s) for s in runs["seed"].dropna()]
    tl = runs["time_limit_s"].dropna() if "time_limit_s" in runs else pd.Series([], dtype=float)
    mem = _meta_get(meta, "memory_limit_MB") or 0
    times = pd.to_numeric(runs.get("time_s"), errors="coerce")
    total = float(np.nansum(times)) if len(times) else 0.0
    sweeps = [json.loads(s) if isinstance(s, str) and s else {} for s in runs["sweep"]]
    keys = [_planner_key(lab, d, exp.properties) for lab, d in zip(runs["label"], sweeps, strict=True)]
    planners = list(dict.fromkeys(keys))
    counts = pd.Series(keys).value_counts()
    props = _run_properties(runs)

    out = [f"liftbench version {version}", f"Experiment {exp.name}"]
    if exp.properties:
        out.append(f"{len(exp.properties)} experiment properties")
        for k, v in exp.properties.items():
            out.append(f"{_prop_name(k)} {_prop_type(v)} = {_value_text(v)}")
    out += [f"Running on {host}", f"Starting at {started}", "<<<|", _setup_text(exp, meta), "|>>>"]
    if cpu:
        out += ["<<<|", str(cpu), "|>>>"]
    out += [
        f"{seeds[0] if seeds else 0} is the random seed",
        f"{float(tl.max()) if len(tl) else 0.0!r} seconds per run",
        f"{float(mem)!r} MB per run",
        f"{int(counts.max()) if len(counts) else 0} runs per planner",
        f"{total!r} seconds spent to collect the data",
        "1 enum types",
        "status|" + "|".join(STATUS_ENUM),
        f"{len(planners)} planners",
    ]
    prog_by_run = {rid: g for rid, g in progress.groupby("run_id")} if len(progress) else {}
    keys_arr = np.array(keys, dtype=object)
    for pname in planners:
        block = runs[keys_arr == pname].sort_values(["seed"], kind="stable")
        first = block.iloc[0]
        common = [f"planner = {first['planner']}", f"label = {first['label']}"]
        try:
            opts = (
                json.loads(first["options"]) if isinstance(first["options"], str) and first["options"] else {}
            )
        except json.JSONDecodeError:
            opts = {}
        common += [f"{k} = {json.dumps(v, sort_keys=True)}" for k, v in sorted(opts.items())]
        out.append(pname)
        out.append(f"{len(common)} common properties")
        out += common
        out.append(f"{len(props)} properties for each run")
        out += [f"{name} {typ}" for name, typ, _ in props]
        out.append(f"{len(block)} runs")
        for _, r in block.iterrows():
            out.append("".join(f"{_fmt(get(r), typ)}; " for _, typ, get in props))
        extra = [_value_text(v) for v in exp.properties.values()]
        lines = [
            _progress_line(progress_samples(prog_by_run[rid], _time_of(r)), extra)
            if rid in prog_by_run
            else ""
            for rid, (_, r) in zip(block["run_id"], block.iterrows(), strict=True)
        ]
        if any(lines):
            names = [f"{_prop_name(k)} {_prop_type(v)}" for k, v in exp.properties.items()]
            out += [
                f"{2 + len(names)} progress properties for each run",
                "time REAL",
                "best cost REAL",
                *names,
                f"{len(block)} runs",
            ]
            out += lines
        out.append(".")
    return "\n".join(out) + "\n"


def _installed_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("liftbench")
    except metadata.PackageNotFoundError:
        return "0.0.0"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", name).strip("_")


def log_paths(path: str | Path, names: Sequence[str]) -> list[Path]:
    """Where the logs go: ``path`` for one experiment, else ``<stem>.NN.<experiment><suffix>`` beside it."""
    path = Path(path)
    if len(names) == 1:
        return [path]
    suffix = path.suffix or ".log"
    stem = path.name[: -len(path.suffix)] if path.suffix else path.name
    return [path.with_name(f"{stem}.{i + 1:02d}.{_safe(n)}{suffix}") for i, n in enumerate(names)]


def write_ompl_log(run_dir: str | Path, path: str | Path) -> list[Path]:
    """Write a run directory as OMPL benchmark log(s); see the module docstring.

    Args:
        run_dir: a liftbench run directory (runs.csv, optional progress.csv and meta.json).
        path: the log file; with several experiments, one file per experiment is written
            beside it as ``<stem>.NN.<experiment><suffix>`` (OMPL's parser reads one experiment per file).

    Returns:
        the log files written, one per experiment, in table order.
    """
    runs, progress, meta = read_run_dir(run_dir)
    if runs.empty:
        raise LiftbenchError(f"{run_dir}: runs.csv has no runs")
    exps = experiments(runs)
    paths = log_paths(path, [e.name for e in exps])
    for exp, p in zip(exps, paths, strict=True):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(format_experiment(exp, progress, meta), encoding="utf-8")
    return paths


@dataclass(frozen=True)
class DatabaseResult:
    """What :func:`write_ompl_database` made.

    Attributes:
        database: the SQLite file.
        logs: the OMPL logs it was made from.
        parser_output: what OMPL's parser printed (``Processing ...`` / ``Parsing data for ...``).
        warnings: parser lines that are not those routine ones (e.g. dropped duplicate progress samples).
    """

    database: Path
    logs: list[Path]
    parser_output: str
    warnings: list[str]


def logs_to_database(logs: Sequence[str | Path], database: str | Path) -> DatabaseResult:
    """Turn OMPL logs into a Planner Arena database with OMPL's own parser (``ompl.tools``).

    An existing database file is replaced (as ``ompl_benchmark_statistics`` does without ``-a``).
    """
    try:
        from ompl.tools import computeViews, readBenchmarkLog
    except ImportError as exc:
        raise LiftbenchError(f"OMPL's benchmark parser is not available ({exc}); pip install ompl") from exc
    database = Path(database)
    database.parent.mkdir(parents=True, exist_ok=True)
    if database.exists():
        database.unlink()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        readBenchmarkLog(str(database), [str(p) for p in logs], False)
        computeViews(str(database), False)
    text = buf.getvalue()
    warn = [
        ln
        for ln in text.splitlines()
        if ln.strip() and not ln.startswith(("Processing ", "Parsing data for "))
    ]
    return DatabaseResult(database, [Path(p) for p in logs], text, warn)


def write_ompl_database(
    run_dir: str | Path, database: str | Path, log: str | Path | None = None
) -> DatabaseResult:
    """Write the run's OMPL logs (default ``<database stem>.log`` beside it) and parse them to a database."""
    database = Path(database)
    log = Path(log) if log is not None else database.with_suffix(".log")
    logs = write_ompl_log(run_dir, log)
    return logs_to_database(logs, database)

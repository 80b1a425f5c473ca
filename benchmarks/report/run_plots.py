"""Run-directory figures, read from runs.csv, progress.csv and paths/*.npz (nothing is re-run).

:func:`plot_cost_time`, :func:`plot_boxes`, :func:`plot_success`, :func:`plot_progress`,
:func:`plot_sweeps`, the strobes of representative runs (:func:`plot_run_strobes`), and
:func:`plot_run`, which writes all of them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from benchmarks.report.arm_plots import plot_joint_series, plot_plan_strobe
from benchmarks.report.figures import FORMATS, _log_axis, _panel_grid, save
from benchmarks.report.summary import RunData, load_run
from dynamics.trajectory import Trajectory
from planners.base import Plan, PlanStatus
from planners.problem import Problem


def load_plan(data: RunData, i: Any) -> Plan | None:
    """The plan of run i rebuilt from ``paths/<run_id>.npz`` (None when the run stored no path)."""
    row = data.runs.loc[i]
    f = data.dir / "paths" / f"{row['run_id']}.npz"
    if not f.exists():
        return None
    with np.load(f) as z:
        arrays = {k: z[k] for k in z.files}
    traj = None
    if "trajectory_q" in arrays:
        traj = Trajectory(*(arrays[f"trajectory_{k}"] for k in ("times", "q", "qd", "qdd", "tau")))
    wp = arrays.get("waypoints")
    if wp is None and traj is not None:
        wp = traj.q
    try:
        status = PlanStatus(row["status"])
    except ValueError:
        status = PlanStatus.FAILED
    return Plan(status=status, planner=str(row["label"]), waypoints=wp, trajectory=traj)


def run_problem(data: RunData, i: Any) -> Problem:
    """The problem of run i: its scenario with the run's scenario sweep values applied."""
    from benchmarks.scenarios import ScenarioError, load_scenario, resolve_field

    row = data.runs.loc[i]
    sweep = json.loads(row["sweep"]) if isinstance(row["sweep"], str) and row["sweep"] else {}
    over = {}
    for k, v in sweep.items():
        try:
            resolve_field(k)
            over[k] = v
        except ScenarioError:
            pass
    for rec in (data.meta.get("suite") or {}).get("families") or []:  # a generated scenario: its table
        if row["scenario"] in rec.get("tables", {}):
            from benchmarks.scenarios import apply_overrides, problem_from_dict

            table = apply_overrides(rec["tables"][row["scenario"]], over)
            return problem_from_dict(table, rec.get("source", ""), default_name=row["scenario"])
    files = (data.meta.get("suite") or {}).get("scenario_files") or {}
    src = files.get(row["scenario"], row["scenario"])
    try:
        return load_scenario(src, overrides=over or None)
    except ScenarioError:
        return load_scenario(row["scenario"], overrides=over or None)


def _successful(runs: pd.DataFrame) -> pd.Series:
    """Success as the summary counts it: status exact and a path the evaluator found valid."""
    ok = runs["status"] == "exact"
    if "valid" in runs:
        ok &= runs["valid"].fillna(False).astype(bool)
    return ok


def _groups(data: RunData) -> list[tuple[str, str]]:
    """(scenario, sweep text) in table order."""
    return list(dict.fromkeys(data.group_key(i) for i in data.runs.index))


def _group_title(key: tuple[str, str]) -> str:
    return key[0] if not key[1] else f"{key[0]}\n{key[1]}"


def _labels(data: RunData) -> list[str]:
    return list(dict.fromkeys(data.runs["label"]))


def _label_colors(data: RunData) -> dict[str, Any]:
    """One colour per planner label: matplotlib's 10-colour cycle, tab20 beyond 10 labels."""
    labels = _labels(data)
    if len(labels) <= 10:
        return {lab: f"C{k}" for k, lab in enumerate(labels)}
    cmap = plt.get_cmap("tab20")
    return {lab: cmap(k % 20) for k, lab in enumerate(labels)}


def representative_runs(data: RunData, key: tuple[str, str]) -> dict[str, Any]:
    """label -> index of the run shown for it in a group: the successful run of median static cost."""
    out: dict[str, Any] = {}
    sub = data.runs[[data.group_key(i) == key for i in data.runs.index]]
    for label in dict.fromkeys(sub["label"]):
        rows = sub[sub["label"] == label]
        ok = rows[_successful(rows)]
        if ok.empty:
            ok = rows[rows["status"].isin(["exact", "approximate"])]
        if ok.empty:
            continue
        cost = ok["static_cost"].astype(float).fillna(np.inf).to_numpy()
        order = np.argsort(cost, kind="stable")
        out[label] = ok.index[order[(len(order) - 1) // 2]]
    return out


def plot_run_strobes(data: RunData, out_dir: Path, fmt: str = "png", max_groups: int = 12) -> list[Path]:
    """One strobe figure and one joint-series figure per scenario x sweep point (at most ``max_groups``)."""
    written = []
    for key in _groups(data)[:max_groups]:
        reps = representative_runs(data, key)
        plans = {}
        for label, i in reps.items():
            p = load_plan(data, i)
            if p is not None and p.waypoints is not None:
                plans[label] = p
        if not plans:
            continue
        problem = run_problem(data, next(iter(reps.values())))
        stem = _file_stem(key)
        written.append(plot_plan_strobe(problem, plans, out_dir / f"strobe_{stem}.{fmt}"))
        written.append(plot_joint_series(problem, plans, out_dir / f"joints_{stem}.{fmt}"))
    return written


def _file_stem(key: tuple[str, str]) -> str:
    import re

    s = key[0] + ("_" + key[1] if key[1] else "")
    return re.sub(r"[^A-Za-z0-9.=-]+", "_", s).strip("_")


def plot_cost_time(data: RunData, path: str | Path, cost: str = "static_cost") -> Path:
    """Cost against planning time (log axis): a point per successful run, a panel per scenario x sweep."""
    from benchmarks.tables import RUNS_COLUMNS

    groups = _groups(data)
    colors = _label_colors(data)
    fig, axes = _panel_grid(len(groups), 3, 4.8, 3.8)
    unit = RUNS_COLUMNS[cost].unit if cost in RUNS_COLUMNS else ""
    for ax, key in zip(axes.ravel(), groups, strict=False):
        sub = data.runs[[data.group_key(i) == key for i in data.runs.index]]
        ok = sub[_successful(sub)]
        for label in dict.fromkeys(sub["label"]):
            r = ok[ok["label"] == label]
            t = r["time_s"].astype(float).to_numpy()
            c = r[cost].astype(float).to_numpy()
            m = np.isfinite(t) & np.isfinite(c) & (t > 0)
            ax.scatter(t[m], c[m], s=28, color=colors[label], alpha=0.8, edgecolor="k", lw=0.4, label=label)
        _log_axis(ax, "x")
        ax.set_xlabel("planning time (s)")
        ax.set_ylabel(f"{cost.replace('_', ' ')} ({unit})" if unit else cost.replace("_", " "))
        ax.set_title(_group_title(key), fontsize=10)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Cost against planning time (successful runs)")
    fig.tight_layout()
    _shared_legend(fig, data)
    return save(fig, path)


def _shared_legend(fig: plt.Figure, data: RunData, extra: Sequence[tuple[Any, str]] = ()) -> None:
    from matplotlib.lines import Line2D

    colors = _label_colors(data)
    handles = [Line2D([], [], marker="o", ls="", color=c, mec="k", mew=0.4, ms=7) for c in colors.values()]
    labels = list(colors)
    for h, lab in extra:
        handles.append(h)
        labels.append(lab)
    # below the panels (call after tight_layout; save() uses bbox_inches="tight", which keeps it)
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=min(len(labels), 5),
        frameon=False,
    )


def plot_boxes(data: RunData, path: str | Path) -> Path:
    """Box plots of planning time (log) and static cost per label, one row per scenario x sweep point."""
    from benchmarks.tables import RUNS_COLUMNS

    groups = _groups(data)
    colors = _label_colors(data)
    labels = _labels(data)
    fig, axes = plt.subplots(
        len(groups), 2, figsize=(max(9.0, 1.2 * len(labels) + 3.0), 3.4 * len(groups)), squeeze=False
    )
    unit = RUNS_COLUMNS["static_cost"].unit
    for row, key in enumerate(groups):
        sub = data.runs[[data.group_key(i) == key for i in data.runs.index]]
        ok = sub[_successful(sub)]
        for col, (q, ylabel, log) in enumerate(
            (("time_s", "planning time (s)", True), ("static_cost", f"static cost ({unit})", False))
        ):
            ax = axes[row, col]
            vals, labs, cols = [], [], []
            for label in labels:
                src = sub if q == "time_s" else ok
                v = src[src["label"] == label][q].astype(float).to_numpy()
                v = v[np.isfinite(v) & ((v > 0) if log else True)]
                if len(v):
                    vals.append(v)
                    labs.append(label)
                    cols.append(colors[label])
            if vals:
                bp = ax.boxplot(vals, patch_artist=True, widths=0.6, medianprops={"color": "k"})
                for patch, c in zip(bp["boxes"], cols, strict=True):
                    patch.set_facecolor(c)
                    patch.set_alpha(0.7)
                ax.set_xticks(
                    range(1, len(labs) + 1),
                    labs,
                    rotation=30 if len(labs) > 4 else 15,
                    ha="right",
                    fontsize=8 if len(labs) > 6 else 9,
                )
            else:
                ax.text(0.5, 0.5, "no successful runs", transform=ax.transAxes, ha="center")
                ax.set_xticks([])
            if log:
                _log_axis(ax, "y")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3, axis="y", which="both")
            ax.set_title(
                _group_title(key).replace("\n", ", ")
                + (" (all runs)" if q == "time_s" else " (successful runs)"),
                fontsize=10,
            )
    fig.tight_layout()
    return save(fig, path)


def _success_table(data: RunData) -> pd.DataFrame:
    """scenario key, label, runs, successes, rate, Wilson interval."""
    from benchmarks.stats import wilson_interval

    rows = []
    ok = _successful(data.runs)
    for key in _groups(data):
        mask = np.array([data.group_key(i) == key for i in data.runs.index])
        for label in _labels(data):
            m = mask & (data.runs["label"] == label).to_numpy()
            n = int(m.sum())
            if n == 0:
                continue
            k = int(ok[m].sum())
            lo, hi = wilson_interval(k, n)
            rows.append(
                {"group": key, "label": label, "runs": n, "successes": k, "rate": k / n, "lo": lo, "hi": hi}
            )
    return pd.DataFrame(rows)


def plot_success(data: RunData, path: str | Path) -> Path:
    """Success rate (status exact, valid path) per label and scenario x sweep point, Wilson 95 % bars."""
    tab = _success_table(data)
    groups = _groups(data)
    labels = _labels(data)
    colors = _label_colors(data)
    width = 0.8 / max(1, len(labels))
    fig, ax = plt.subplots(figsize=(max(7.0, 0.22 * len(groups) * max(1, len(labels)) + 3.0), 4.2))
    for k, label in enumerate(labels):
        xs, ys, lo, hi = [], [], [], []
        for g, key in enumerate(groups):
            r = tab[(tab["label"] == label) & tab["group"].apply(lambda x, key=key: x == key)]
            if r.empty:
                continue
            xs.append(g - 0.4 + width * (k + 0.5))
            ys.append(100 * float(r["rate"].iloc[0]))
            lo.append(100 * (float(r["rate"].iloc[0]) - float(r["lo"].iloc[0])))
            hi.append(100 * (float(r["hi"].iloc[0]) - float(r["rate"].iloc[0])))
        ax.bar(
            xs,
            ys,
            width * 0.95,
            color=colors[label],
            label=label,
            yerr=[lo, hi],
            capsize=3,
            error_kw={"lw": 0.8},
        )
    ax.set_xticks(range(len(groups)), [_group_title(g) for g in groups], fontsize=9)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.18 if any(g[1] for g in groups) else -0.1),
        ncol=min(len(labels), 5),
        frameon=False,
        fontsize=9,
    )
    ax.set_title("Success rate (status exact, valid path); bars: Wilson 95 % interval", fontsize=10)
    fig.tight_layout()
    return save(fig, path)


def progress_curves(data: RunData, run_ids: Sequence[str], grid: np.ndarray) -> np.ndarray:
    """(runs, len(grid)) best cost so far at each grid time (s); NaN before a run's first solution."""
    out = np.full((len(run_ids), len(grid)), np.nan)
    prog = data.progress
    for r, rid in enumerate(run_ids):
        p = prog[prog["run_id"] == rid].sort_values("time_s", kind="stable")
        if p.empty:
            continue
        t = p["time_s"].astype(float).to_numpy()
        c = np.minimum.accumulate(np.where(np.isfinite(p["best_cost"].astype(float)), p["best_cost"], np.inf))
        idx = np.searchsorted(t, grid, side="right") - 1
        vals = np.where(idx >= 0, c[np.clip(idx, 0, None)], np.nan)
        out[r] = np.where(np.isfinite(vals), vals, np.nan)
    return out


def plot_progress(data: RunData, path: str | Path) -> Path | None:
    """Anytime progress: median best cost over seeds (line) and its 25-75 % band, log time axis.

    Only labels with progress rows are drawn; the median is drawn where at least half the runs
    have a solution. Returns None when the run has no progress data.
    """
    if data.progress.empty:
        return None
    colors = _label_colors(data)
    ids_with = set(data.progress["run_id"])
    groups = [
        k
        for k in _groups(data)
        if any(data.runs.at[i, "run_id"] in ids_with for i in data.runs.index if data.group_key(i) == k)
    ]
    if not groups:
        return None
    fig, axes = _panel_grid(len(groups), 3, 4.8, 3.8)
    tpos = data.progress["time_s"].astype(float)
    tpos = tpos[tpos > 0]
    tlim = (
        float(data.runs["time_limit_s"].astype(float).max())
        if "time_limit_s" in data.runs
        else float(tpos.max())
    )
    t0 = float(tpos.min()) if len(tpos) else 1e-3
    grid = np.logspace(np.log10(t0), np.log10(max(tlim, t0 * 10)), 200)
    drawn: dict[str, Any] = {}
    for ax, key in zip(axes.ravel(), groups, strict=False):
        sub = data.runs[[data.group_key(i) == key for i in data.runs.index]]
        for label in dict.fromkeys(sub["label"]):
            rows = sub[(sub["label"] == label) & sub["run_id"].isin(ids_with)]
            if rows.empty:
                continue
            ids = list(rows["run_id"])
            # each curve ends where the label's runs ended (planning time, or the last sample)
            last = data.progress[data.progress["run_id"].isin(ids)]["time_s"].astype(float).max()
            tend = max(float(np.nanmax(rows["time_s"].astype(float).to_numpy(na_value=np.nan))), float(last))
            curves = progress_curves(data, ids, grid)
            curves = np.where(np.isfinite(curves), curves, np.inf)  # unsolved counts as worst
            have = np.isfinite(curves).sum(axis=0)
            enough = (have >= max(1, math.ceil(len(ids) / 2))) & (grid <= tend * 1.0001)
            with np.errstate(invalid="ignore"):  # inf - inf between two unsolved runs: nan, not drawn
                med, q25, q75 = (np.percentile(curves, q, axis=0) for q in (50, 25, 75))
            med, q25, q75 = (np.where(enough & np.isfinite(a), a, np.nan) for a in (med, q25, q75))
            (line,) = ax.plot(grid, med, color=colors[label], lw=1.8, drawstyle="steps-post")
            ax.fill_between(grid, q25, q75, color=colors[label], alpha=0.2, step="post", lw=0)
            drawn.setdefault(label, (line, len(ids)))
        _log_axis(ax, "x")
        ax.set_xlabel("time since the planner started (s)")
        ax.set_ylabel("best cost so far (planner's objective)")
        ax.set_title(_group_title(key), fontsize=10)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Anytime progress: median over seeds (line), 25-75 % band; unsolved runs count as worst")
    fig.tight_layout()
    fig.legend(
        [h for h, _ in drawn.values()],
        [f"{lab} ({n} seeds)" for lab, (_, n) in drawn.items()],
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=min(len(drawn), 4),
        frameon=False,
    )
    return save(fig, path)


def plot_sweeps(data: RunData, out_dir: Path, fmt: str = "png") -> list[Path]:
    """One figure per numeric sweep field with >= 2 values: median static cost, median time and
    success rate against the field, one line per label, one row per scenario."""
    from benchmarks.tables import RUNS_COLUMNS

    written = []
    ok_all = _successful(data.runs)
    colors = _label_colors(data)
    for fld in data.sweep_fields:
        vals = pd.to_numeric(data.sweep[fld], errors="coerce")
        if vals.dropna().nunique() < 2:
            continue
        scenarios = list(dict.fromkeys(data.runs["scenario"]))
        fig, axes = plt.subplots(len(scenarios), 3, figsize=(13.5, 3.4 * len(scenarios)), squeeze=False)
        for r, scen in enumerate(scenarios):
            ms = (data.runs["scenario"] == scen) & vals.notna()
            for label in dict.fromkeys(data.runs.loc[ms, "label"]):
                m = ms & (data.runs["label"] == label)
                xs = sorted(vals[m].unique())
                if len(xs) < 2:
                    continue
                cost, tim, rate = [], [], []
                for x in xs:
                    mm = m & (vals == x)
                    okm = mm & ok_all
                    cost.append(
                        np.nanmedian(data.runs.loc[okm, "static_cost"].astype(float)) if okm.any() else np.nan
                    )
                    tim.append(
                        np.nanmedian(data.runs.loc[mm, "time_s"].astype(float)) if mm.any() else np.nan
                    )
                    rate.append(100.0 * okm.sum() / max(1, mm.sum()))
                for ax, y in zip(axes[r], (cost, tim, rate), strict=True):
                    ax.plot(xs, y, "o-", color=colors[label], label=label)
            unit = RUNS_COLUMNS["static_cost"].unit
            for ax, yl in zip(
                axes[r],
                (f"median static cost ({unit})", "median planning time (s)", "success rate (%)"),
                strict=True,
            ):
                ax.set_xlabel(_field_label(fld))
                ax.set_ylabel(yl)
                ax.grid(alpha=0.3, which="both")
                ax.set_title(scen, fontsize=10)
            _log_axis(axes[r, 1], "y")
            axes[r, 2].set_ylim(-5, 105)
        fig.suptitle(f"Sweep over {fld}")
        fig.tight_layout()
        _shared_legend(fig, data)
        written.append(save(fig, out_dir / f"sweep_{fld.replace('.', '_')}.{fmt}"))
    return written


def _field_label(fld: str) -> str:
    name = fld.split(".")[-1]
    for suffix, unit in (("_kg", "kg"), ("_deg", "deg"), ("_s", "s"), ("_m", "m"), ("_Nm", "N·m")):
        if name.endswith(suffix):
            return f"{name[: -len(suffix)].replace('_', ' ')} ({unit})"
    return name.replace("_", " ")


def plot_run(run_dir: str | Path, fmt: str = "png", out_dir: str | Path | None = None) -> list[Path]:
    """Every figure of a run directory, from its tables and stored paths (nothing is re-run).

    Writes into ``out_dir`` (default ``<run_dir>/figures``): ``cost_time``, ``boxes``,
    ``success``, ``progress`` (anytime planners), ``sweep_<field>`` (sweeps), and per scenario x
    sweep point ``strobe_<...>`` and ``joints_<...>``.

    Args:
        run_dir: a liftbench run directory.
        fmt: "png", "svg" or "pdf".

    Returns:
        the files written.
    """
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    data = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else data.dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if data.runs.empty:
        return written
    written.append(plot_cost_time(data, out / f"cost_time.{fmt}"))
    written.append(plot_boxes(data, out / f"boxes.{fmt}"))
    written.append(plot_success(data, out / f"success.{fmt}"))
    p = plot_progress(data, out / f"progress.{fmt}")
    if p is not None:
        written.append(p)
    written += plot_sweeps(data, out, fmt)
    written += plot_run_strobes(data, out, fmt)
    return written

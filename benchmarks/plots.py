"""Figures (matplotlib, Agg backend): the arm and its world, plans, benchmark results.

Plan figures (given a problem and plans): :func:`plot_plan_strobe` (the arm at evenly spaced
times, tip path coloured by time, one panel per planner), :func:`plot_joint_series` (joint angles
and torques over time, torque limits drawn), :func:`animate_plan` (a GIF, see
:mod:`benchmarks.animation`).

Run-directory figures (read from runs.csv, progress.csv and paths/*.npz; nothing is re-run):
:func:`plot_cost_time`, :func:`plot_boxes`, :func:`plot_success`, :func:`plot_progress`,
:func:`plot_sweeps`, and :func:`plot_run`, which writes all of them.

Search figures: :func:`plot_grid2d_search` (thesis figures 2.5 / 2.6) and
:func:`plot_lattice_search` (slices through the set a grid planner expanded on a 3-D lattice).

Timing of a plan for the pictures: its own trajectory if it has one, else the fixed-duration law
(:func:`dynamics.timing.fixed_duration_trajectory`, duration ``problem.duration_s``) along its
smoothed path, as the evaluator does (:func:`plan_trajectory`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection

from benchmarks.report import RunData, load_run
from dynamics.trajectory import Trajectory
from planners.base import Plan, PlanStatus
from planners.obstacles import Box, Circle, Floor
from planners.problem import Problem

FORMATS = ("png", "svg", "pdf")


def draw_world(ax: plt.Axes, problem: Problem) -> None:
    """Obstacles and floor of a problem on axes in metres."""
    reach = problem.arm.reach * 1.1
    for ob in problem.obstacles:
        if isinstance(ob, Circle):
            ax.add_patch(plt.Circle(ob.center_m, ob.radius_m, color="0.55", zorder=1))
        elif isinstance(ob, Box):
            w, h = ob.max_m[0] - ob.min_m[0], ob.max_m[1] - ob.min_m[1]
            ax.add_patch(plt.Rectangle(ob.min_m, w, h, color="0.55", zorder=1))
        elif isinstance(ob, Floor):
            ax.axhspan(-reach * 2, ob.height_m, color="0.85", zorder=0)
            ax.axhline(ob.height_m, color="0.4", lw=1, zorder=1)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.plot([0], [0], marker="^", color="0.25", ms=11, zorder=5)  # the arm's base


def draw_arm(
    ax: plt.Axes,
    problem: Problem,
    q: np.ndarray,
    color: str = "C0",
    alpha: float = 1.0,
    label: str | None = None,
    payload: bool = True,
) -> None:
    """One configuration q (n,) rad: links as thick lines, joints as dots, payload as a square."""
    pts = problem.arm.joint_positions(np.asarray(q, dtype=float))
    lw = max(2.0, 200 * problem.link_radius_m) if problem.link_radius_m else 3.0
    ax.plot(
        pts[:, 0],
        pts[:, 1],
        "-o",
        color=color,
        lw=lw,
        ms=4,
        alpha=alpha,
        label=label,
        solid_capstyle="round",
        zorder=3,
    )
    if payload and problem.arm.payload > 0:
        ax.plot(
            pts[-1, 0],
            pts[-1, 1],
            "s",
            color="k",
            ms=4 + 1.2 * np.sqrt(problem.arm.payload),
            alpha=alpha,
            zorder=4,
        )


def save(fig: plt.Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write a figure (format from the file suffix: png, svg, pdf), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_problem(problem: Problem, path: str | Path, extra: Sequence[np.ndarray] = ()) -> Path:
    """The arm at start (blue) and goal (orange) with obstacles, floor and payload."""
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_world(ax, problem)
    draw_arm(ax, problem, problem.start, "C0", label="start")
    draw_arm(ax, problem, problem.goal, "C1", label="goal")
    for q in extra:
        draw_arm(ax, problem, q, "0.6", alpha=0.5)
    ax.set_title(f"{problem.name}: payload {problem.arm.payload:g} kg")
    ax.legend(loc="upper left")
    return save(fig, path)


# =========================================================================== plans


def plan_path_curve(problem: Problem, plan: Plan) -> Any:
    """The executed path of a waypoint plan, as the evaluator defines it (``benchmarks.metrics``):
    the planner's B-spline, else the evaluator's checked B-spline fit of the raw path, else a C2
    spline through it. Returns a :class:`dynamics.paths.JointPath`, or the waypoints if all coincide."""
    from benchmarks.metrics import EVAL_SMOOTH, executed_path

    wp = np.asarray(plan.waypoints, dtype=float)
    raw = plan.stats.get("raw_waypoints")
    raw = wp if raw is None else np.asarray(raw, dtype=float)
    step = min(problem.cost_step_rad, problem.motion_resolution_rad)
    path = executed_path(problem, plan, raw, EVAL_SMOOTH, step)
    return wp if path is None else path


def plan_trajectory(problem: Problem, plan: Plan, samples: int = 201) -> Trajectory:
    """The timed trajectory shown for a plan (see the module docstring).

    Args:
        problem: the plan's problem (arm, duration T).
        plan: a solved plan (waypoints or a trajectory).
        samples: samples of the fixed-duration law.

    Returns:
        :class:`Trajectory`: times s, q rad, qd, qdd, tau N·m.
    """
    if plan.trajectory is not None:
        return plan.trajectory
    if plan.waypoints is None or len(plan.waypoints) == 0:
        raise ValueError(f"plan of {plan.planner!r} has no path ({plan.status.value})")
    from dynamics.timing import fixed_duration_trajectory

    wp = np.asarray(plan.waypoints, dtype=float)
    if len(wp) == 1 or np.allclose(wp, wp[0]):
        t = np.linspace(0.0, problem.duration_s, samples)
        q = np.repeat(wp[:1], samples, axis=0)
        z = np.zeros_like(q)
        return Trajectory(t, q, z, z.copy(), problem.arm.inverse_dynamics(q, z, z))
    return fixed_duration_trajectory(problem.arm, plan_path_curve(problem, plan), problem.duration_s, samples)


def sample_trajectory(traj: Trajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q (m, n) and tau (m, n) of a trajectory, linearly interpolated at ``times`` (s)."""
    t = np.asarray(traj.times, dtype=float)
    times = np.clip(np.asarray(times, dtype=float), t[0], t[-1])
    q = np.column_stack([np.interp(times, t, traj.q[:, j]) for j in range(traj.q.shape[1])])
    tau = np.column_stack([np.interp(times, t, traj.tau[:, j]) for j in range(traj.tau.shape[1])])
    return q, tau


def _log_axis(ax: plt.Axes, which: str = "x") -> None:
    """Log scale with plain-number labels at 1, 2, 5 x 10^k (no crowded minor labels)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    lo, hi = ax.get_xlim() if which == "x" else ax.get_ylim()
    decades = np.log10(hi / lo) if lo > 0 and hi > 0 else 3.0
    subs = (
        tuple(float(k) for k in range(1, 10))
        if decades < 1.0
        else ((1.0, 2.0, 5.0) if decades < 2.5 else (1.0,))
    )
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _panel_grid(
    n: int, ncols: int = 3, w: float = 4.6, h: float = 4.2, **kw: Any
) -> tuple[plt.Figure, np.ndarray]:
    ncols = max(1, min(ncols, n))
    nrows = max(1, math.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False, **kw)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes


def _time_cmap() -> Any:
    """viridis without its palest yellow (which vanishes on a white background)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("time", plt.get_cmap("viridis")(np.linspace(0.0, 0.88, 256)))


def plot_plan_strobe(
    problem: Problem, plans: Mapping[str, Plan], path: str | Path, frames: int = 8, ncols: int = 3
) -> Path:
    """Strobe picture: the arm at ``frames`` evenly spaced times along each plan, one panel per plan.

    Obstacles, floor and payload are drawn; the arm fades in with time; the tip path is coloured
    by time (colour bar in s).

    Args:
        problem: the problem all plans solve.
        plans: label -> plan (unsolved plans get an empty panel saying so).
        path: output file (png / svg / pdf).
        frames: arm poses per panel (>= 2, start and goal included).
    """
    if not plans:
        raise ValueError("plot_plan_strobe needs at least one plan")
    frames = max(2, int(frames))
    ncols = 4 if len(plans) > 6 and ncols == 3 else ncols
    fig, axes = _panel_grid(len(plans), ncols, 4.4, 4.4, layout="constrained")
    cmap = _time_cmap()
    tmax = 0.0
    trajs: dict[str, Trajectory | None] = {}
    for label, plan in plans.items():
        try:
            trajs[label] = (
                plan_trajectory(problem, plan) if plan.solved or plan.trajectory is not None else None
            )
        except ValueError:
            trajs[label] = None
        if trajs[label] is not None:
            tmax = max(tmax, trajs[label].duration_s)
    norm = plt.Normalize(0.0, tmax or 1.0)
    for ax, (label, plan) in zip(axes.ravel(), plans.items(), strict=False):
        draw_world(ax, problem)
        traj = trajs[label]
        if traj is None:
            ax.text(
                0.5, 0.5, f"no path\n({plan.status.value})", transform=ax.transAxes, ha="center", va="center"
            )
            ax.set_title(label)
            continue
        ts = np.linspace(traj.times[0], traj.times[-1], frames)
        qs, _ = sample_trajectory(traj, ts)
        for k, (t, q) in enumerate(zip(ts, qs, strict=True)):
            alpha = 0.3 + 0.7 * k / (frames - 1)
            draw_arm(ax, problem, q, color=cmap(norm(t)), alpha=alpha)
        tip = problem.arm.tip(traj.q)
        seg = np.stack([tip[:-1], tip[1:]], axis=1)
        lc = LineCollection(seg, cmap=cmap, norm=norm, lw=2.5, zorder=6)
        lc.set_array(0.5 * (traj.times[:-1] + traj.times[1:]))
        ax.add_collection(lc)
        ax.plot(*tip[0], "o", color=cmap(norm(traj.times[0])), ms=6, mec="k", zorder=7)
        ax.plot(*tip[-1], "*", color=cmap(norm(traj.times[-1])), ms=11, mec="k", zorder=7)
        sub = f"T = {traj.duration_s:.2f} s"
        if plan.waypoints is not None and len(plan.waypoints) > 1:
            sub = f"static cost {problem.path_static_cost(plan.waypoints):.5g}, " + sub
        ax.set_title(f"{label}\n{sub}", fontsize=10)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=axes.ravel().tolist(), shrink=0.8, pad=0.02)
    cb.set_label("time (s)")
    fig.suptitle(
        f"{problem.name}: payload {problem.arm.payload:g} kg, arm every {tmax / (frames - 1):.2f} s"
        if tmax
        else problem.name
    )
    return save(fig, path)


def plot_joint_series(problem: Problem, plans: Mapping[str, Plan], path: str | Path) -> Path:
    """Joint angles (deg, top row) and joint torques (N·m, bottom row) over time, one column per joint.

    One colour per plan; the torque limits ±tau_max are dashed red lines.
    """
    n = problem.n
    fig, axes = plt.subplots(2, n, figsize=(4.0 * n, 6.2), sharex=True, squeeze=False)
    drawn = 0
    cmap = plt.get_cmap("tab20")
    colors = [f"C{i}" if len(plans) <= 10 else cmap(i % 20) for i in range(len(plans))]
    for i, (label, plan) in enumerate(plans.items()):
        try:
            traj = plan_trajectory(problem, plan) if plan.solved or plan.trajectory is not None else None
        except ValueError:
            traj = None
        if traj is None:
            continue
        drawn += 1
        for j in range(n):
            axes[0, j].plot(traj.times, np.rad2deg(traj.q[:, j]), color=colors[i], lw=1.6, label=label)
            axes[1, j].plot(traj.times, traj.tau[:, j], color=colors[i], lw=1.6, label=label)
    for j in range(n):
        lim = float(problem.tau_max[j])
        for s in (1, -1):
            axes[1, j].axhline(
                s * lim, color="red", ls="--", lw=1.2, label="torque limit" if s == 1 else None
            )
        axes[0, j].set_title(f"joint {j + 1}")
        axes[0, j].set_ylabel(f"q{j + 1} (deg)")
        axes[1, j].set_ylabel(f"τ{j + 1} (N·m)")
        axes[1, j].set_xlabel("time (s)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    own = [p.trajectory is not None for p in plans.values()]
    law = (
        "planners' own trajectories"
        if all(own)
        else f"fixed-T law, T = {problem.duration_s:g} s"
        + ("; trajectory planners: their own" if any(own) else "")
    )
    fig.suptitle(f"{problem.name}: joint angles and torques ({law})")
    fig.tight_layout()
    if drawn:
        handles, labels = axes[1, 0].get_legend_handles_labels()
        fig.legend(
            handles,
            labels,
            loc="upper center",
            ncol=min(len(labels), 5),
            bbox_to_anchor=(0.5, 0.0),
            frameon=False,
        )
    return save(fig, path)


def animate_plan(
    problem: Problem,
    plan: Plan,
    path: str | Path,
    fps: int = 15,
    max_frames: int = 90,
    frames: int | None = None,
) -> Path:
    """GIF of the arm lifting the payload along the plan's timed trajectory, torque bars beside it.

    See :func:`benchmarks.animation.animate_plan`.
    """
    from benchmarks.animation import animate_plan as _animate

    return _animate(problem, plan, path, fps=fps, max_frames=max_frames, frames=frames)


# =========================================================================== run directories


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


# =========================================================================== search pictures


@dataclass
class LatticeSearch:
    """A lattice planner's final search, kept for pictures.

    Attributes:
        planner: the planner name (``dijkstra``, ``astar``, ``modified_dijkstra``).
        plan: the plan it returned.
        lattice: the :class:`planners.lattice.Lattice` of its final search.
        result: that search's :class:`planners.search_kernel.SearchResult` (g = cost-to-come, state).
        expanded_total: expansions over all of the planner's searches (heuristic tables and
            coarse stages included).
    """

    planner: str
    plan: Plan
    lattice: Any
    result: Any
    expanded_total: int


def lattice_search(
    problem: Problem,
    resolution_deg: float = 5.0,
    planner: str = "dijkstra",
    time_limit_s: float = 120.0,
    **options: Any,
) -> LatticeSearch:
    """Run a registered lattice planner and keep its final search's arrays (which the plan drops).

    The planner runs unchanged through ``get_planner(...).plan``; the lattice it builds and the
    searches it runs are recorded by wrapping the ``build_lattice`` and ``search`` names of
    :mod:`planners.grid_planners` for the duration of the call. The final search is the last one
    with a goal (heuristic tables search exhaustively, without one).
    """
    from planners import grid_planners as gp
    from planners.base import Budget, get_planner

    lattices: list[Any] = []
    searches: list[tuple[Any, int, Any]] = []
    real_build, real_search = gp.build_lattice, gp.search

    def build(*a: Any, **kw: Any) -> Any:
        lat = real_build(*a, **kw)
        lattices.append(lat)
        return lat

    def run(graph: Any, start: int, goal: int, *a: Any, **kw: Any) -> Any:
        res = real_search(graph, start, goal, *a, **kw)
        searches.append((graph, int(goal), res))
        return res

    gp.build_lattice, gp.search = build, run
    try:
        plan = get_planner(planner, resolution_deg=resolution_deg, **options).plan(
            problem, Budget(time_limit_s=time_limit_s)
        )
    finally:
        gp.build_lattice, gp.search = real_build, real_search
    final = [s for s in searches if s[1] >= 0]
    if not final or not lattices:
        raise ValueError(f"{planner} ran no lattice search ({plan.status.value}: {plan.message})")
    graph, _, res = final[-1]
    lat = next((la for la in reversed(lattices) if la.n_nodes == graph.n_nodes), lattices[-1])
    return LatticeSearch(planner, plan, lat, res, sum(s[2].expanded for s in searches))


def _search_cmap() -> Any:
    """Cost-to-come shading: darker nearer the start (the thesis's convention)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("search", plt.get_cmap("Blues_r")(np.linspace(0.0, 0.85, 256)))


def plot_lattice_search(
    problem: Problem,
    path: str | Path,
    resolution_deg: float = 5.0,
    planners: Sequence[str] = ("dijkstra", "astar", "modified_dijkstra"),
    slices: int = 4,
) -> Path:
    """Slices through the nodes a lattice search touched, shaded by cost-to-come (darker: nearer the start).

    A 3-joint problem: one row per planner, one column per slice at a fixed q1 (chosen where
    the optimal path crosses, evenly along it); each panel shows (q2, q3) in degrees, touched
    nodes shaded by g, invalid nodes black, untouched ones white, and the path's nodes in that
    slice. Rows share the colour scale so that the planners compare directly.
    """
    from matplotlib.patches import Patch

    if problem.n != 3:
        raise ValueError(f"plot_lattice_search draws 3-joint problems, got n = {problem.n}")
    runs = [lattice_search(problem, resolution_deg, p) for p in planners]
    ref = runs[0]
    lat = ref.lattice
    if any(r.lattice.shape != lat.shape for r in runs):
        raise ValueError("the planners' final searches ran on lattices of different shapes")
    if not ref.result.found:
        raise ValueError(f"{ref.planner} found no path at {resolution_deg:g} deg: {ref.result.status}")
    coords = lat.coords(ref.result.path)
    lo, hi = int(coords[:, 0].min()), int(coords[:, 0].max())
    pick = np.unique(np.linspace(lo, hi, max(1, slices)).round().astype(int))
    gmax = max(float(np.max(r.result.g[np.isfinite(r.result.g)])) for r in runs)
    norm = plt.Normalize(0.0, gmax)
    cmap = _search_cmap()
    fig, axes = plt.subplots(
        len(runs), len(pick), figsize=(3.4 * len(pick) + 1.6, 3.3 * len(runs) + 1.0), squeeze=False
    )
    res_rad = lat.resolution_rad
    ext = [
        np.rad2deg(lat.q_lo[2] - res_rad / 2),
        np.rad2deg(lat.q_lo[2] + (lat.shape[2] - 0.5) * res_rad),
        np.rad2deg(lat.q_lo[1] - res_rad / 2),
        np.rad2deg(lat.q_lo[1] + (lat.shape[1] - 0.5) * res_rad),
    ]
    for r, run in enumerate(runs):
        g = run.result.g.reshape(lat.shape)
        invalid = ((run.lattice.evaluated == 1) & (run.lattice.valid == 0)).reshape(lat.shape)
        pc = run.lattice.coords(run.result.path) if run.result.found else np.zeros((0, 3), int)
        touched = int(np.isfinite(run.result.g).sum())
        expl = f"{touched:,} touched, {run.expanded_total:,} expansions"
        for c, k1 in enumerate(pick):
            ax = axes[r, c]
            rgba = np.ones((*lat.shape[1:], 4))
            gs = g[k1]
            fin = np.isfinite(gs)
            rgba[fin] = cmap(norm(gs[fin]))
            rgba[invalid[k1]] = (0.0, 0.0, 0.0, 1.0)
            ax.imshow(rgba, origin="lower", extent=ext, aspect="auto", interpolation="nearest")
            on = pc[pc[:, 0] == k1]
            if len(on):
                ax.plot(
                    np.rad2deg(lat.q_lo[2] + on[:, 2] * res_rad),
                    np.rad2deg(lat.q_lo[1] + on[:, 1] * res_rad),
                    "o",
                    color="C1",
                    ms=5,
                    mec="k",
                    mew=0.5,
                )
            ax.set_title(f"{run.planner}: q1 = {np.rad2deg(lat.q_lo[0] + k1 * res_rad):.0f}°", fontsize=10)
            ax.set_xlabel("q3 (deg)")
            if c == 0:
                ax.set_ylabel(f"{run.planner}\n({expl})\nq2 (deg)", fontsize=9)
    fig.subplots_adjust(
        bottom=0.08 + 0.12 / len(runs),
        top=0.92 - 0.1 / len(runs),
        wspace=0.3,
        hspace=0.5,
        left=0.09,
        right=0.87,
    )
    cax = fig.add_axes((0.895, 0.25, 0.015, 0.55))
    cb = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    cb.set_label("cost-to-come g ((N·m)²·rad)")
    handles = [
        Patch(color="k", label="invalid node (torque limit or collision)"),
        Patch(facecolor="white", edgecolor="0.5", label="not touched by the search"),
        plt.Line2D(
            [], [], marker="o", ls="", color="C1", mec="k", label="the planner's path: nodes in the slice"
        ),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False, fontsize=9)
    fig.suptitle(
        f"{problem.name}: lattice search at {resolution_deg:g}°, slices at fixed q1 "
        f"(darker: nearer the start)"
    )
    return save(fig, path)


def plot_grid2d_search(figure: str, path: str | Path, size: int = 20) -> Path:
    """Thesis figure 2.5 (no obstacle) or 2.6 (an obstacle): the cells Dijkstra touched, by cost-to-come.

    Darker cells are nearer the start (smaller cost-to-come), as in the thesis; white cells were
    never touched; obstacles are black; the path runs from the start (circle) to the goal (star).
    The grids are :func:`planners.grid2d.thesis_figure_grid` (the seed describes the figures, not
    their sizes).
    """
    from matplotlib.patches import Patch

    from planners import grid2d

    if figure not in ("2.5", "2.6"):
        raise ValueError(f"figure must be '2.5' or '2.6', got {figure!r}")
    res = grid2d.thesis_figure_data(obstacle=(figure == "2.6"), size=size)
    rows, cols = res.free.shape
    g = res.g
    gmax = float(np.nanmax(g)) if np.isfinite(g).any() else 1.0
    norm = plt.Normalize(0.0, gmax)
    cmap = _search_cmap()
    rgba = np.ones((rows, cols, 4))
    fin = np.isfinite(g)
    rgba[fin] = cmap(norm(g[fin]))
    rgba[~res.free] = (0.0, 0.0, 0.0, 1.0)
    fig, ax = plt.subplots(figsize=(5.6, 4.9))
    ax.imshow(rgba, origin="upper", interpolation="nearest", extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xticks(np.arange(-0.5, cols, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, rows, 1), minor=True)
    ax.grid(which="minor", color="0.75", lw=0.4)
    ax.tick_params(which="minor", length=0)
    if len(res.path):
        ax.plot(res.path[:, 1], res.path[:, 0], "-", color="C1", lw=2.2, label=f"path (cost {res.cost:g})")
    ax.plot(res.start[1], res.start[0], "o", color="C1", mec="k", ms=10, label="start")
    ax.plot(res.goal[1], res.goal[0], "*", color="C1", mec="k", ms=15, label="goal")
    ax.set_xlabel("column (cell)")
    ax.set_ylabel("row (cell)")
    cb = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.85)
    cb.set_label("cost-to-come (steps)")
    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(facecolor="white", edgecolor="0.5"), Patch(color="k")]
    labels += ["not searched", "obstacle"] if figure == "2.6" else ["not searched"]
    handles = handles[: len(labels)]
    ax.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False
    )
    what = "with an obstacle" if figure == "2.6" else "without obstacles"
    ax.set_title(
        f"Thesis figure {figure}: Dijkstra {what}\n{int(res.touched.sum())} of {rows * cols} cells "
        f"searched, {res.expanded} selected (darker: nearer the start)",
        fontsize=10,
    )
    fig.tight_layout()
    return save(fig, path)

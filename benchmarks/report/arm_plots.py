"""Pictures of the arm: its world, a problem, plans as strobes, joint angles and torques over time.

Timing of a plan for the pictures: its own trajectory if it has one, else the dynamic ruler's timing
of its executed path (:func:`benchmarks.metrics.ruler`: the cheapest timing at ``problem.duration_s``
within every limit, or the time-optimal one when T is too short), as the evaluator scores it
(:func:`plan_trajectory`); the fixed-duration minimum-jerk law only when the ruler finds no timing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from benchmarks.report.figures import _panel_grid, save
from dynamics.trajectory import Trajectory
from planners.base import Plan
from planners.problem import Problem
from planners.problem.obstacles import Box, Circle, Floor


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
        samples: samples of the fixed-duration law (used only when the ruler finds no timing).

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
    from benchmarks.metrics import ruler
    from dynamics.paths import JointPath

    path = plan_path_curve(problem, plan)
    if isinstance(path, JointPath):
        res = ruler(problem, path)
        if res.found and res.trajectory is not None:
            return res.trajectory
    return fixed_duration_trajectory(problem.arm, path, problem.duration_s, samples)


def sample_trajectory(traj: Trajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q (m, n) and tau (m, n) of a trajectory, linearly interpolated at ``times`` (s)."""
    t = np.asarray(traj.times, dtype=float)
    times = np.clip(np.asarray(times, dtype=float), t[0], t[-1])
    q = np.column_stack([np.interp(times, t, traj.q[:, j]) for j in range(traj.q.shape[1])])
    tau = np.column_stack([np.interp(times, t, traj.tau[:, j]) for j in range(traj.tau.shape[1])])
    return q, tau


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

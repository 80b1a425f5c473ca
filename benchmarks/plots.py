"""Figures (matplotlib, Agg backend): the arm and its world, plans, benchmark results."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from planners.obstacles import Box, Circle, Floor
from planners.problem import Problem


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
    ax.plot([0], [0], marker="s", color="k", ms=8, zorder=5)


def draw_arm(ax: plt.Axes, problem: Problem, q: np.ndarray, color: str = "C0", alpha: float = 1.0,
             label: str | None = None, payload: bool = True) -> None:
    """One configuration q (n,) rad: links as thick lines, joints as dots, payload as a square."""
    pts = problem.arm.joint_positions(np.asarray(q, dtype=float))
    lw = max(2.0, 200 * problem.link_radius_m) if problem.link_radius_m else 3.0
    ax.plot(pts[:, 0], pts[:, 1], "-o", color=color, lw=lw, ms=4, alpha=alpha, label=label,
            solid_capstyle="round", zorder=3)
    if payload and problem.arm.payload > 0:
        ax.plot(pts[-1, 0], pts[-1, 1], "s", color="k", ms=4 + 1.2 * np.sqrt(problem.arm.payload),
                alpha=alpha, zorder=4)


def save(fig: plt.Figure, path: str | Path, dpi: int = 120) -> Path:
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

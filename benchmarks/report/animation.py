"""``liftbench plan ... --animate out.gif``: the arm lifting its payload, with torque bars beside it.

liftbench's answer to the thesis's OpenGL simulation: matplotlib's animation written by Pillow
(``matplotlib.animation.PillowWriter``), so no video codec or display is needed. The motion is
the plan's own trajectory when it has one, else the fixed-duration law along its smoothed path
(:func:`benchmarks.report.arm_plots.plan_trajectory`), played in real time at ``fps`` frames per second
(fewer frames, each further apart, when that would exceed ``max_frames``).

The frames are rendered by matplotlib's Agg canvas with blitting (the world, axes and limits are
drawn once; each frame redraws only the arm, the trail, the bars and the clock) and written as a
GIF by Pillow, which is several times faster than ``matplotlib.animation.PillowWriter`` (that one
redraws the whole figure two or three times per frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.report.arm_plots import draw_arm, draw_world, plan_trajectory, plt, sample_trajectory
from planners.base import Plan
from planners.problem import Problem


def frame_count(duration_s: float, fps: int, max_frames: int) -> int:
    """Frames of an animation: real time at ``fps`` (both ends included), at most ``max_frames``, >= 2."""
    return max(2, min(int(max_frames), round(duration_s * fps) + 1))


def animate_plan(
    problem: Problem,
    plan: Plan,
    path: str | Path,
    fps: int = 15,
    max_frames: int = 90,
    frames: int | None = None,
) -> Path:
    """Write a GIF of the arm moving along the plan, joint torque bars (N·m) with limits beside it.

    Args:
        problem: the plan's problem (world, arm, payload, torque limits).
        plan: a solved plan.
        path: output GIF file.
        fps: frames per second of the GIF.
        max_frames: upper bound on the number of frames.
        frames: exact number of frames (overrides fps / max_frames for the count; >= 2).

    Returns:
        the path written. The GIF has :func:`frame_count` frames (or ``frames``).
    """
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"the animation is written as a GIF; give a .gif file name, not {path.name!r}")
    traj = plan_trajectory(problem, plan)
    n_frames = int(frames) if frames is not None else frame_count(traj.duration_s, fps, max_frames)
    if n_frames < 2:
        raise ValueError(f"an animation needs at least 2 frames, got {n_frames}")
    times = np.linspace(traj.times[0], traj.times[-1], n_frames)
    qs, taus = sample_trajectory(traj, times)
    tip = problem.arm.tip(traj.q)
    n = problem.n
    lim = np.asarray(problem.tau_max, dtype=float)

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(8.6, 4.4), gridspec_kw={"width_ratios": [1.35, 1]})
    draw_world(ax, problem)
    ax.plot(tip[:, 0], tip[:, 1], color="0.6", lw=1, ls=":", zorder=2)
    draw_arm(ax, problem, problem.goal, color="0.75", alpha=0.5, payload=False, label="goal")
    (arm_line,) = ax.plot([], [], "-o", color="C0", lw=4, ms=5, solid_capstyle="round", zorder=5)
    (load,) = ax.plot([], [], "s", color="k", ms=4 + 1.2 * np.sqrt(max(problem.arm.payload, 0.0)), zorder=6)
    (trail,) = ax.plot([], [], color="C1", lw=2, zorder=4, label="tip path")
    ax.legend(loc="upper left", fontsize=8)
    title = ax.set_title("")

    x = np.arange(1, n + 1)
    pct = 100.0 * taus / lim  # torque as a percentage of each joint's limit
    top = max(110.0, 1.1 * float(np.max(np.abs(pct))))
    bars = bx.bar(x, np.zeros(n), color="C2", edgecolor="k", width=0.6)
    values = [bx.text(x[j], 0, "", ha="center", va="bottom", fontsize=8) for j in range(n)]
    bx.axhline(100, color="red", ls="--", lw=1.5, label="torque limit")
    bx.axhline(-100, color="red", ls="--", lw=1.5)
    bx.axhline(0, color="k", lw=0.8)
    bx.set_xticks(x, [f"joint {j}\n(±{lim[j - 1]:g} N·m)" for j in x], fontsize=8)
    bx.set_ylim(-top, top)
    bx.set_ylabel("joint torque / limit (%)")
    bx.grid(alpha=0.3, axis="y")
    bx.legend(loc="upper right", fontsize=8)
    bx.set_title("joint torques (value in N·m on each bar)", fontsize=9)
    fig.suptitle(f"{problem.name} — {plan.planner or 'plan'}: payload {problem.arm.payload:g} kg")
    fig.tight_layout()

    def update(k: int):
        pts = problem.arm.joint_positions(qs[k])
        arm_line.set_data(pts[:, 0], pts[:, 1])
        load.set_data([pts[-1, 0]], [pts[-1, 1]])
        upto = traj.times <= times[k] + 1e-12
        trail.set_data(tip[upto, 0], tip[upto, 1])
        for j, b in enumerate(bars):
            b.set_height(pct[k, j])
            ratio = abs(pct[k, j]) / 100.0
            b.set_color("C3" if ratio > 1.0 else ("C1" if ratio > 0.8 else "C2"))
            b.set_edgecolor("k")
            values[j].set_position((x[j], pct[k, j] + (2 if pct[k, j] >= 0 else -2)))
            values[j].set_va("bottom" if pct[k, j] >= 0 else "top")
            values[j].set_text(f"{taus[k, j]:.0f}")
        title.set_text(f"t = {times[k]:.2f} s of {traj.duration_s:.2f} s")
        return [arm_line, load, trail, title, *bars, *values]

    dynamic = [arm_line, load, trail, title, *bars, *values]
    for a in dynamic:
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in range(n_frames):
        canvas.restore_region(background)
        for a in update(k):
            a.axes.draw_artist(a)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        images.append(
            Image.fromarray(np.ascontiguousarray(rgb)).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        )
    plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    frame_ms = 1000.0 * traj.duration_s / (n_frames - 1) if traj.duration_s > 0 else 1000.0 / fps
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=max(20, round(frame_ms)),
        loop=0,
        optimize=False,
    )
    return path

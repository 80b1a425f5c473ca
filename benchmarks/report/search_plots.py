"""Search figures: the thesis's figures 2.5 / 2.6 (:func:`plot_grid2d_search`) and slices through the
set a grid planner expanded on a 3-D lattice (:func:`plot_lattice_search`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from benchmarks.report.figures import save
from planners.base import Plan
from planners.problem import Problem


@dataclass
class LatticeSearch:
    """A lattice planner's final search, kept for pictures.

    Attributes:
        planner: the planner name (``dijkstra``, ``astar``, ``modified_dijkstra``).
        plan: the plan it returned.
        lattice: the :class:`planners.grid.lattice.Lattice` of its final search.
        result: that search's :class:`planners.grid.search_kernel.SearchResult` (g = cost-to-come, state).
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
    :mod:`planners.grid.grid_planners` for the duration of the call. The final search is the last one
    with a goal (heuristic tables search exhaustively, without one). ``dijkstra`` runs the thesis's
    forward search (``search_direction="forward"``) unless the options say otherwise: its arrays are
    the cost-to-come field this figure draws.
    """
    from planners.base import Budget, get_planner
    from planners.grid import grid_planners as gp

    lattices: list[Any] = []
    searches: list[tuple[Any, int, Any]] = []
    real_build, real_search = gp.build_lattice, gp.search

    def build(*a: Any, **kw: Any) -> Any:
        lat = real_build(*a, **kw)
        lattices.append(lat)
        return lat

    def run(graph: Any, start: Any, goal: Any, *a: Any, **kw: Any) -> Any:
        res = real_search(graph, start, goal, *a, **kw)
        # a goal search: goal nodes with connector costs, or one goal node (-1: an exhaustive search)
        has_goal = kw.get("goal_cost") is not None or int(np.ravel(goal)[0]) >= 0
        searches.append((graph, 1 if has_goal else -1, res))
        return res

    if planner == "dijkstra":
        options.setdefault("search_direction", "forward")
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
    The grids are :func:`planners.grid.grid2d.thesis_figure_grid` (the seed describes the figures, not
    their sizes).
    """
    from matplotlib.patches import Patch

    from planners.grid import grid2d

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

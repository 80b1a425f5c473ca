"""The thesis's 2-D examples (sec. 2.2) on the same search kernel as the joint-lattice planners.

A plain occupancy grid, 8 neighbours, every step costing 1, diagonals included (the
thesis's convention: "每個網格到鄰近網格的距離均為 1"). On the kernel's stride graph
that is node rate 1 and direction length 1, so each edge costs 0.5 (1 + 1) 1 = 1.

* :func:`thesis_3x3` is the worked example of figure 2.3 and steps (1)-(10): the nodes
  numbered as printed (S 1 4 / 2 3 6 / 5 7 G, S = 0, G = 8), ties selected in order of
  that number, with the OPEN and CLOSE lists after every step.
* :func:`thesis_figure_data` gives the searched cells and their cost-to-come for the
  examples of figures 2.5 (no obstacle) and 2.6 (an obstacle), for plots.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.grid.lattice import direction_steps
from planners.grid.search_kernel import CLOSED, NEW, StrideGraph, search

#: Figure 2.3 as printed: the label of each cell, row by row.
THESIS_3X3_ROWS = (("S", "1", "4"), ("2", "3", "6"), ("5", "7", "G"))


def grid_graph(free: np.ndarray) -> StrideGraph:
    """The 8-neighbour unit-cost graph of an occupancy grid.

    Args:
        free: (rows, cols) bool, True where a cell may be entered.

    Returns:
        a :class:`StrideGraph` whose node index is row * cols + col.
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise ValueError(f"an occupancy grid is 2-D, got shape {free.shape}")
    rows, cols = free.shape
    steps = direction_steps(2, "full")
    N = rows * cols
    bits = np.zeros((N, 1), np.uint8)
    rr, cc = np.divmod(np.arange(N), cols)
    for d, (dr, dc) in enumerate(steps):
        r2, c2 = rr + dr, cc + dc
        inside = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
        ok = inside & free.reshape(-1)
        ok[inside] &= free[r2[inside], c2[inside]]
        bits[ok, 0] |= np.uint8(1 << d)
    return StrideGraph(np.ones(N), bits, steps @ np.array([cols, 1]), np.ones(len(steps)))


@dataclass
class GridSearch:
    """A search on an occupancy grid, in grid terms.

    Attributes:
        free: (rows, cols) bool.
        start, goal: (row, col) cells.
        status: the kernel's status ("found", "unreachable").
        cost: cost of the path (number of steps), inf when none.
        path: (k, 2) cells start..goal.
        selected: (m, 2) cells in the order they were selected from OPEN (with ``trace``; else empty).
        g: (rows, cols) cost-to-come of every touched cell, nan elsewhere.
        touched: (rows, cols) cells generated during the search (given a cost).
        closed: (rows, cols) cells selected (CLOSE list at the end).
        expanded: number of selections.
        trace: per step, the thesis's table: select, children, OPEN, CLOSE (labels), or None.
    """

    free: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]
    status: str
    cost: float
    path: np.ndarray
    selected: np.ndarray
    g: np.ndarray
    touched: np.ndarray
    closed: np.ndarray
    expanded: int
    trace: list[dict[str, Any]] | None = None
    labels: dict[int, str] = field(default_factory=dict)


def grid_search(
    free: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    numbering: np.ndarray | None = None,
    labels: dict[int, str] | None = None,
    trace: bool = False,
) -> GridSearch:
    """Dijkstra on an 8-neighbour unit-cost grid, by the shared kernel.

    Args:
        free: (rows, cols) bool, True where a cell may be entered.
        start, goal: (row, col).
        numbering: (rows, cols) distinct ints, the node numbers that break ties (default row-major).
        labels: node number -> printed label, for the trace (default the number itself).
        trace: record the thesis's per-step table (tiny grids only).
    """
    free = np.asarray(free, dtype=bool)
    rows, cols = free.shape
    for name, cell in (("start", start), ("goal", goal)):
        r, c = cell
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"{name} {cell} is outside the {rows}x{cols} grid")
        if not free[r, c]:
            raise ValueError(f"{name} {cell} is an occupied cell")
    graph = grid_graph(free)
    rank = None
    if numbering is not None:
        rank = np.asarray(numbering, dtype=np.int64).reshape(-1)
        if rank.size != rows * cols or len(np.unique(rank)) != rank.size:
            raise ValueError("numbering must give every cell a distinct number")
    s = start[0] * cols + start[1]
    t = goal[0] * cols + goal[1]
    res = search(graph, s, t, rank=rank, trace=trace)
    number = np.arange(rows * cols) if rank is None else rank
    lab = labels or {}

    def name(x: int | None) -> str | None:
        return None if x is None else lab.get(int(x), str(int(x)))

    steps = None
    if res.trace is not None:
        steps = []
        for st in res.trace:
            sel = st["select"]
            entry: dict[str, Any] = {"select": [name(sel[0]), name(sel[1]), sel[2]]}
            if sel[0] == int(number[t]):
                entry["goal_reached"] = True
            else:
                for key in ("children", "open", "close"):
                    entry[key] = [[name(a), name(b), c] for a, b, c in st[key]]
            steps.append(entry)
    g = np.where(res.state != NEW, res.g, np.nan).reshape(rows, cols)
    sel_cells = np.empty((0, 2), dtype=np.int64)
    if res.trace is not None:
        inv = {int(number[i]): i for i in range(rows * cols)}
        sel_cells = np.array([divmod(inv[int(st["select"][0])], cols) for st in res.trace], dtype=np.int64)
    path = np.array([divmod(int(v), cols) for v in res.path], dtype=np.int64).reshape(-1, 2)
    return GridSearch(
        free=free, start=tuple(start), goal=tuple(goal), status=res.status, cost=res.cost, path=path,
        selected=sel_cells, g=g, touched=(res.state != NEW).reshape(rows, cols),
        closed=(res.state == CLOSED).reshape(rows, cols), expanded=res.expanded, trace=steps, labels=lab,
    )


def thesis_3x3() -> GridSearch:
    """The worked example of figure 2.3: S at the top left, G at the bottom right, traced step by step."""
    labels = {0: "S", 8: "G", **{i: str(i) for i in range(1, 8)}}
    inv = {v: k for k, v in labels.items()}
    numbering = np.array([[inv[x] for x in row] for row in THESIS_3X3_ROWS])
    return grid_search(np.ones((3, 3), bool), (0, 0), (2, 2), numbering=numbering, labels=labels, trace=True)


def thesis_figure_grid(obstacle: bool, size: int = 20) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    """The occupancy grid, start and goal of liftbench's figures 2.5 / 2.6.

    The seed text describes the figures (a grid without and with an obstacle, the
    searched cells coloured by cost-to-come) but not their sizes, so these are
    liftbench's stand-ins: a size x size grid, start near the lower left, goal near the
    upper right and, for figure 2.6, an L-shaped wall between them.
    """
    if size < 8:
        raise ValueError("the figure grids need size >= 8")
    free = np.ones((size, size), bool)
    start = (size - 3, 2)
    goal = (2, size - 3)
    if obstacle:
        a, b = size // 4, 3 * size // 4
        free[a, a:b + 1] = False  # horizontal arm
        free[a:b + 1, b] = False  # vertical arm
    return free, start, goal


def thesis_figure_data(obstacle: bool, size: int = 20) -> GridSearch:
    """Searched cells and cost-to-come of figure 2.5 (``obstacle=False``) or 2.6 (``obstacle=True``).

    Use ``result.touched`` (the coloured cells), ``result.g`` (their cost-to-come, the
    colour: darker = smaller) and ``result.path``.
    """
    free, start, goal = thesis_figure_grid(obstacle, size)
    return grid_search(free, start, goal)

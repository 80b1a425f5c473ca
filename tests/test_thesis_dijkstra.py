"""The thesis's 2-D Dijkstra examples (sec. 2.2) on the shared kernel: the golden 3 x 3 table, figures 2.5 / 2.6."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from planners.grid.grid2d import grid_graph, grid_search, thesis_3x3, thesis_figure_data, thesis_figure_grid

GOLDEN = json.loads((Path(__file__).parent / "data" / "dijkstra_3x3.json").read_text())


def _rows(x):
    return [list(e) for e in x]


@pytest.fixture(scope="module")
def traced():
    return thesis_3x3()


def test_golden_selection_order_path_and_cost(traced):
    assert [s["select"][0] for s in traced.trace] == [s["select"][0] for s in GOLDEN["steps"]]
    assert [s["select"][0] for s in traced.trace] == ["S", "1", "2", "3", "4", "5", "6", "7", "G"]
    labels = {(r, c): GOLDEN["grid_rows"][r][c] for r in range(3) for c in range(3)}
    assert [labels[tuple(p)] for p in traced.path.tolist()] == GOLDEN["path"] == ["S", "3", "G"]
    assert traced.cost == GOLDEN["cost"] == 2


@pytest.mark.parametrize("step", range(len(GOLDEN["steps"])))
def test_golden_table_step_by_step(traced, step):
    """Selected node, children, OPEN and CLOSE after every step equal the thesis's table."""
    gold = GOLDEN["steps"][step]
    ours = traced.trace[step]
    assert ours["select"] == list(gold["select"])
    if gold.get("goal_reached"):
        assert ours.get("goal_reached") is True
        assert step == len(GOLDEN["steps"]) - 1
        return
    assert _rows(ours["children"]) == _rows(gold["children"])
    assert _rows(ours["open"]) == _rows(gold["open"])
    assert _rows(ours["close"]) == _rows(gold["close"])


def test_golden_trace_length(traced):
    assert len(traced.trace) == len(GOLDEN["steps"]) == 9
    assert traced.expanded == 9


def _explicit_grid_costs(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Unit-cost 8-neighbour distances by scipy on an explicitly built graph."""
    rows, cols = free.shape
    r, c, w = [], [], []
    for i in range(rows):
        for j in range(cols):
            if not free[i, j]:
                continue
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di or dj) and 0 <= a < rows and 0 <= b < cols and free[a, b]:
                        r.append(i * cols + j)
                        c.append(a * cols + b)
                        w.append(1.0)
    A = csr_matrix((w, (r, c)), shape=(rows * cols,) * 2)
    return sp_dijkstra(A, indices=start[0] * cols + start[1]).reshape(rows, cols)


@pytest.mark.parametrize("obstacle", [False, True])
def test_figure_data_costs_match_an_explicit_graph(obstacle):
    data = thesis_figure_data(obstacle)
    free, start, goal = thesis_figure_grid(obstacle)
    ref = _explicit_grid_costs(free, start)
    assert data.status == "found"
    assert data.cost == ref[goal]
    # every touched cell carries its final cost-to-come for closed cells, an upper bound for open ones
    closed = data.closed
    np.testing.assert_array_equal(data.g[closed], ref[closed])
    assert np.all(data.g[data.touched] >= ref[data.touched])
    assert np.all(np.isnan(data.g[~data.touched]))
    # the path: free cells, 8-neighbour unit steps, from start to goal
    p = data.path
    assert tuple(p[0]) == start and tuple(p[-1]) == goal
    assert np.all(free[p[:, 0], p[:, 1]])
    assert np.all(np.abs(np.diff(p, axis=0)).max(axis=1) == 1)
    assert len(p) - 1 == data.cost


def test_figures_without_and_with_obstacle():
    plain = thesis_figure_data(False)
    wall = thesis_figure_data(True)
    free, start, goal = thesis_figure_grid(False)
    # without obstacles every step costs 1, diagonals included: the cost is the Chebyshev distance
    assert plain.cost == max(abs(start[0] - goal[0]), abs(start[1] - goal[1]))
    rr, cc = np.indices(free.shape)
    cheb = np.maximum(np.abs(rr - start[0]), np.abs(cc - start[1]))
    np.testing.assert_array_equal(plain.g[plain.closed], cheb[plain.closed])
    # the obstacle makes the path longer and the search touch more cells
    assert wall.cost > plain.cost
    assert wall.touched.sum() > plain.touched.sum()
    assert not np.any(wall.touched & ~thesis_figure_grid(True)[0])


def test_grid_graph_unit_costs_and_bad_input():
    g = grid_graph(np.ones((4, 5), bool))
    assert np.all(g.rate == 1) and np.all(g.dir_length == 1)
    assert g.edge_count() == 2 * (4 * 4 + 3 * 5 + 2 * 3 * 4)  # horizontal + vertical + diagonal pairs
    with pytest.raises(ValueError):
        grid_search(np.ones((3, 3), bool), (0, 0), (3, 3))
    blocked = np.ones((3, 3), bool)
    blocked[1, 1] = False
    with pytest.raises(ValueError):
        grid_search(blocked, (1, 1), (2, 2))
    # fully walled goal: unreachable, reported, not raised
    free = np.ones((5, 5), bool)
    free[:, 2] = False
    assert grid_search(free, (0, 0), (4, 4)).status == "unreachable"

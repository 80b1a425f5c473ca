"""``liftbench thesis``: the seed's worked examples, reproduced, against the thesis's own numbers."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from liftbench_tiny_run import liftbench
from PIL import Image

from benchmarks.report import thesis
from dynamics.arm import PlanarArm

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> tuple[Path, str]:
    d = tmp_path_factory.mktemp("thesis")
    proc = liftbench("thesis", "--out", str(d / "thesis"), cwd=d)
    return d / "thesis", proc.stdout


def test_thesis_command_writes_its_tables_and_figures(out):
    d, stdout = out
    names = {p.name for p in d.iterdir()}
    assert {
        "dijkstra_3x3.csv",
        "dijkstra_3x3.md",
        "fig2_5.png",
        "fig2_6.png",
        "bspline_example.md",
        "fig2_8.png",
        "fig2_9.png",
        "bspline_errors.csv",
        "torque_check.csv",
        "torque_check.md",
        "lattice_search.png",
        "thesis.md",
    } <= names
    for name in ("fig2_5.png", "fig2_6.png", "fig2_8.png", "fig2_9.png", "lattice_search.png"):
        with Image.open(d / name) as im:
            assert im.format == "PNG" and im.size[0] > 500 and im.size[1] > 300
    assert "selected S 1 2 3 4 5 6 7 G; path S -> 3 -> G, cost 2" in stdout


def test_3x3_trace_equals_the_thesis_table_list_by_list(out):
    expected = json.loads((DATA / "dijkstra_3x3.json").read_text())
    got = thesis.dijkstra_3x3_trace()
    assert got["path"] == expected["path"] and got["cost"] == expected["cost"]
    assert len(got["steps"]) == len(expected["steps"]) == 9
    for k, (g, e) in enumerate(zip(got["steps"], expected["steps"], strict=True), start=1):
        assert list(g["select"]) == e["select"], k
        assert bool(g.get("goal_reached")) == bool(e.get("goal_reached")), k
        for key in ("children", "open", "close"):
            assert [list(x) for x in g.get(key, [])] == e.get(key, []), (k, key)
    # the written table says the same, in the thesis's notation
    d, _ = out
    rows = list(csv.DictReader(open(d / "dijkstra_3x3.csv", encoding="utf-8")))
    assert [r["step"] for r in rows] == [str(i) for i in range(1, 10)]
    assert rows[0]["select"] == "(S, 0)" and rows[0]["OPEN"] == "(1_S, 1), (2_S, 1), (3_S, 1)"
    assert rows[3]["children"].endswith("(G_3, 2)")
    assert rows[7]["CLOSE"] == "(S, 0), (1_S, 1), (2_S, 1), (3_S, 1), (4_1, 2), (5_2, 2), (6_1, 2), (7_2, 2)"
    assert rows[8]["select"].startswith("(G_3, 2)")


def test_three_point_bspline_example():
    ex = thesis.bspline_three_point_example()
    np.testing.assert_array_equal(ex["knots"], [0, 0, 0, 1, 1, 1])
    assert np.max(ex["basis_max_diff"]) < 1e-12 and ex["curve_max_diff"] < 1e-12


def test_figure_examples_errors_decrease_with_more_control_points():
    exs = thesis.bspline_examples(samples=801)
    err = {(e.figure, e.order, e.reading): e.max_error for e in exs}
    assert len(err) == 8
    for reading in ("control points on the curve", "least-squares fit"):
        for k in (3, 4):
            assert err[("2.9", k, reading)] < err[("2.8", k, reading)]
    # 10 control points on cos x: the curve stays within 0.03 of it (sagitta of the control polygon)
    assert err[("2.9", 3, "control points on the curve")] < 0.03
    # the least-squares fit of 50 samples is an order of magnitude closer
    assert err[("2.9", 4, "least-squares fit")] < 1e-3


def test_printed_torques_against_the_rnea():
    """(2-34), (2-36) agree with the RNEA; (2-37) only with c23 read as s23 (ERRATA sec. 3); at rest all."""
    rows = {(r.joint, r.reading, r.state): r.max_abs_diff_Nm for r in thesis.torque_check(n_states=300)}
    assert rows[(1, "printed", "moving")] > 1.0
    for j in (1, 2, 3):
        assert rows[(j, "erratum applied", "moving")] < 1e-9
        assert rows[(j, "printed", "at rest")] < 1e-9
    for j in (2, 3):
        assert rows[(j, "printed", "moving")] < 1e-9
    # the printed error is exactly -(m3/2 + M) l1 l3 (c23 - s23) W123
    arm = PlanarArm([0.4, 0.35, 0.25], [4.0, 3.0, 2.0], 5.0)
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-3, 3, (3, 50, 3))
    diff = thesis.thesis_printed_torques(arm, q, qd, qdd)[:, 0] - arm.inverse_dynamics(q, qd, qdd)[:, 0]
    c23, s23 = np.cos(q[:, 1] + q[:, 2]), np.sin(q[:, 1] + q[:, 2])
    np.testing.assert_allclose(diff, -(2 / 2 + 5) * 0.4 * 0.25 * (c23 - s23) * qd.sum(axis=1) ** 2, atol=1e-9)

"""Figures from a run directory made by the real runner, the plan figures and the animation."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from liftbench_tiny_run import liftbench, tiny_run
from PIL import Image

from benchmarks.report import animation, arm_plots, run_plots, search_plots, summary
from benchmarks.report.animation import frame_count
from benchmarks.scenarios import load_scenario


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tiny_run(tmp_path_factory.getbasetemp() / "tiny-shared")


@pytest.fixture(scope="module")
def data(run_dir):
    return summary.load_run(run_dir)


def _png_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as im:
        assert im.format == "PNG"
        return im.size


def test_plot_run_writes_every_figure(run_dir, tmp_path):
    written = run_plots.plot_run(run_dir, "png", out_dir=tmp_path)
    names = {p.name for p in written}
    expected = {
        "cost_time.png",
        "boxes.png",
        "success.png",
        "progress.png",
        "sweep_payload_kg.png",
        "strobe_two-link_payload_kg=0.png",
        "strobe_two-link_payload_kg=2.png",
        "joints_two-link_payload_kg=0.png",
        "joints_two-link_payload_kg=2.png",
    }
    assert names == expected
    for p in written:
        assert p.parent == tmp_path and p.stat().st_size > 5000, p
        w, h = _png_size(p)
        assert w >= 500 and h >= 350, (p.name, w, h)
    # one strobe panel per planner (two, side by side) plus the colour bar: wider than tall
    w, h = _png_size(tmp_path / "strobe_two-link_payload_kg=0.png")
    assert w > 1.4 * h
    # the joint figure has one column per joint of the two-link arm
    w, h = _png_size(tmp_path / "joints_two-link_payload_kg=0.png")
    assert 0.9 < w / h < 2.0


def test_svg_and_pdf_on_request(data, tmp_path):
    svg = run_plots.plot_cost_time(data, tmp_path / "c.svg")
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    text = svg.read_text()
    assert "planning time (s)" in text or "planning" in text
    pdf = run_plots.plot_success(data, tmp_path / "s.pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    with pytest.raises(ValueError, match="format"):
        run_plots.plot_run(data.dir, "jpg", out_dir=tmp_path)


def test_progress_curves_follow_progress_csv(data):
    """test_detour reports (0.001 s, 2c) then (0.002 s, c), c its own cost: the curve is that step."""
    det = data.runs[data.runs["label"] == "detour"]
    ids = list(det["run_id"])
    c = det["planner_cost"].to_numpy(dtype=float)
    grid = np.array([0.0005, 0.0015, 0.002, 0.5])
    curves = run_plots.progress_curves(data, ids, grid)
    assert np.all(np.isnan(curves[:, 0]))
    np.testing.assert_allclose(curves[:, 1], 2 * c)
    np.testing.assert_allclose(curves[:, 2], c)
    np.testing.assert_allclose(curves[:, 3], c)


def test_plans_from_paths_and_their_trajectory_match_the_evaluator(data):
    """The figures' trajectory is the evaluator's dynamic ruler: same duration and peak torques as runs.csv."""
    reps = run_plots.representative_runs(data, ("two-link", "payload_kg=2"))
    assert set(reps) == set(data.runs["label"])
    for label, i in reps.items():
        row = data.runs.loc[i]
        plan = run_plots.load_plan(data, i)
        assert plan is not None and plan.solved and plan.planner == label
        assert len(plan.waypoints) == row["n_waypoints"]
        problem = run_plots.run_problem(data, i)
        assert problem.arm.payload == pytest.approx(2.0)
        np.testing.assert_allclose(plan.waypoints[0], problem.start, atol=1e-12)
        traj = arm_plots.plan_trajectory(problem, plan, samples=801)
        assert traj.times[0] == 0 and traj.times[-1] == pytest.approx(row["dynamic_duration_s"], rel=1e-9)
        np.testing.assert_allclose(traj.qd[[0, -1]], 0, atol=1e-9)
        peak = np.abs(traj.tau).max(axis=0)
        np.testing.assert_allclose(peak, json.loads(row["peak_dynamic_torque_Nm"]), rtol=1e-9)


def test_sample_trajectory_interpolates():
    from dynamics.trajectory import Trajectory

    t = np.array([0.0, 1.0, 2.0])
    q = np.array([[0.0, 1.0], [1.0, 3.0], [2.0, 5.0]])
    traj = Trajectory(t, q, q * 0, q * 0, 10 * q)
    qs, taus = arm_plots.sample_trajectory(traj, np.array([0.5, 1.5, 9.0]))
    np.testing.assert_allclose(qs, [[0.5, 2.0], [1.5, 4.0], [2.0, 5.0]])
    np.testing.assert_allclose(taus, 10 * qs)


def test_animation_has_the_expected_frames(data, tmp_path):
    i = run_plots.representative_runs(data, ("two-link", "payload_kg=0"))["detour"]
    problem, plan = run_plots.run_problem(data, i), run_plots.load_plan(data, i)
    gif = animation.animate_plan(problem, plan, tmp_path / "lift.gif", fps=8)
    n = frame_count(problem.duration_s, 8, 90)
    assert n == round(problem.duration_s * 8) + 1
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == n
        assert im.size[0] > 500
    with pytest.raises(ValueError, match="GIF"):
        animation.animate_plan(problem, plan, tmp_path / "lift.png")
    assert frame_count(100.0, 15, 90) == 90 and frame_count(0.0, 15, 90) == 2


def test_plan_cli_plot_and_animate(tmp_path):
    proc = liftbench(
        "plan",
        "two-link",
        "--planner",
        "dijkstra",
        "--set",
        "resolution_deg=15",
        "--plot",
        "strobe.png",
        "--animate",
        "lift.gif",
        cwd=tmp_path,
    )
    assert "wrote strobe.png" in proc.stdout and "wrote lift.gif" in proc.stdout
    assert _png_size(tmp_path / "strobe.png")[0] > 300
    # the animation plays the evaluator's timing in real time: the ruler's, of the duration it printed
    # (the scenario's T, or the path's time-optimal duration when T is shorter)
    shown = float(proc.stdout.split("dynamic_duration_s ")[1].split()[0])
    assert shown >= load_scenario("two-link").duration_s * (1 - 1e-3)
    with Image.open(tmp_path / "lift.gif") as im:
        assert im.n_frames == frame_count(shown, 15, 90)


def test_show_plot_still_works(tmp_path):
    p = arm_plots.plot_problem(load_scenario("shelf"), tmp_path / "shelf.png")
    assert _png_size(p)[0] > 300


def test_lattice_search_picture(tmp_path):
    problem = load_scenario("thesis-lift")
    d = search_plots.lattice_search(problem, 15.0, "dijkstra")
    a = search_plots.lattice_search(problem, 15.0, "astar")
    assert d.result.found and a.result.found
    assert d.result.expanded == d.plan.stats["expanded"]
    assert a.result.cost == pytest.approx(d.result.cost, rel=1e-9)
    # A* touches no more of the lattice than Dijkstra; cost-to-come is smallest at a start connector's
    # node, and the path begins at one, with its connector's cost
    assert np.isfinite(a.result.g).sum() <= np.isfinite(d.result.g).sum()
    from planners.grid.grid_planners import _connect

    ends = _connect(problem, d.lattice, None)
    g = d.result.g
    assert g.min() == pytest.approx(g[ends.starts].min()) and np.all(g[ends.starts] <= ends.start_costs + 1e-12)
    k = list(ends.starts).index(d.result.path[0])
    assert g[d.result.path[0]] == pytest.approx(ends.start_costs[k])
    p = search_plots.plot_lattice_search(
        problem, tmp_path / "lattice.png", resolution_deg=15.0, planners=("dijkstra", "astar"), slices=3
    )
    w, h = _png_size(p)
    assert w > h > 400

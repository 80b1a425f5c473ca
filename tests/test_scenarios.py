"""Shipped scenarios load and are feasible; malformed files get one clear message naming the field."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from benchmarks.scenarios import ScenarioError, list_scenarios, load_scenario, read_scenario
from planners.problem import Problem


def lattice_connects(problem: Problem, res_deg: float) -> bool:
    """Independent feasibility check: start and goal in one component of the valid joint lattice
    (scipy connected components; edges = valid straight motions between 3^n-1 neighbours)."""
    n, d = problem.n, np.deg2rad(res_deg)
    axes = [np.arange(problem.q_min[j], problem.q_max[j] + 1e-9, d) for j in range(n)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    shape = grid.shape[:-1]
    flat = grid.reshape(-1, n)
    valid = problem.is_valid(flat)
    idx = np.arange(len(flat)).reshape(shape)
    rows, cols = [], []
    for off in itertools.product([-1, 0, 1], repeat=n):
        if not any(off):
            continue
        sa = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape, strict=True))
        sb = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip(off, shape, strict=True))
        a, b = idx[sa].ravel(), idx[sb].ravel()
        keep = valid[a] & valid[b]
        a, b = a[keep], b[keep]
        ok = problem.motion_valid(flat[a], flat[b])
        rows.append(a[ok])
        cols.append(b[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(flat),) * 2)
    _, label = connected_components(graph, directed=False)

    def attach(q):  # nearest valid node joined to q by a valid segment
        order = np.argsort(np.linalg.norm(flat - q, axis=1))
        for i in order[:50]:
            if valid[i] and problem.motion_valid(q, flat[i]):
                return i
        return None

    s, g = attach(problem.start), attach(problem.goal)
    return s is not None and g is not None and label[s] == label[g]


def test_shipped_scenarios_listed():
    assert {"thesis-lift", "heavy-lift", "shelf", "two-link"} <= set(list_scenarios())


@pytest.mark.parametrize("name", list_scenarios())
def test_scenario_loads_valid_and_feasible(name):
    p = load_scenario(name)
    assert p.name == name
    assert p.is_valid(p.start) and p.is_valid(p.goal)
    assert lattice_connects(p, 10.0), f"{name}: no feasible path on the 10-degree lattice"


def test_thesis_lift_matches_the_brief():
    p = load_scenario("thesis-lift")
    np.testing.assert_allclose(p.arm.lengths, [0.4, 0.35, 0.25])
    np.testing.assert_allclose(p.arm.masses, [4, 3, 2])
    assert p.arm.payload == 5.0
    np.testing.assert_allclose(np.rad2deg(p.start), [-90, 0, 0])
    assert not p.obstacles


def test_heavy_lift_straight_path_breaks_a_torque_limit():
    p = load_scenario("heavy-lift")
    line = p.start + np.linspace(0, 1, 200)[:, None] * (p.goal - p.start)
    assert p.in_bounds(line).all() and not p.torque_ok(line).all()


def test_shelf_straight_path_collides():
    p = load_scenario("shelf")
    line = p.start + np.linspace(0, 1, 200)[:, None] * (p.goal - p.start)
    assert p.torque_ok(line).all() and not p.collision_free(line).all()


def test_two_link_is_two_links():
    assert load_scenario("two-link").n == 2


def test_load_by_path_and_overrides(tmp_path):
    raw_path = Path(read_scenario("thesis-lift")[1])
    p = load_scenario(raw_path, overrides={"payload_kg": 10.0})
    assert p.arm.payload == 10.0
    p = load_scenario("thesis-lift", overrides={"arm.masses_kg": [1.0, 1.0, 1.0]})
    np.testing.assert_allclose(p.arm.masses, [1, 1, 1])
    with pytest.raises(ScenarioError, match=r"payload_kgg.*valid fields"):
        load_scenario("thesis-lift", overrides={"payload_kgg": 1.0})


def test_unknown_scenario_lists_valid_ones():
    with pytest.raises(ScenarioError, match="thesis-lift"):
        load_scenario("thesis-lfit")


GOOD = Path(__file__).parent.parent / "benchmarks" / "scenarios" / "thesis-lift.toml"


def write_variant(tmp_path, old: str, new: str) -> Path:
    text = GOOD.read_text()
    assert old in text, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old, new, field, reason",
    [
        ("payload_kg = 5.0", "payload_kgs = 5.0", "arm.payload_kgs", "unknown key"),
        ("[objective]", "[objectives]", "objectives", "unknown key"),
        ("masses_kg = [4.0, 3.0, 2.0]", "masses_kg = [4.0, 3.0]", "arm.masses_kg", "must have 3 entries"),
        ("torque_max_Nm = [120, 70, 30]", "torque_max_Nm = [120, 70]", "limits.torque_max_Nm", "must have 3"),
        ("lengths_m = [0.4, 0.35, 0.25]", "lengths_m = [0.4, -0.35, 0.25]", "arm.lengths_m[1]", "must be positive"),
        ("masses_kg = [4.0, 3.0, 2.0]", "masses_kg = [4.0, 0.0, 2.0]", "arm.masses_kg[1]", "must be positive"),
        ("payload_kg = 5.0", "payload_kg = \"heavy\"", "arm.payload_kg", "must be a number"),
        ("start_deg = [-90, 0, 0]", "start_deg = [-100, 0, 0]", "task.start_deg", "joint 1 at -100.000 deg is outside"),
        ("goal_deg = [60, -30, 30]", "goal_deg = [60, -30, 170]", "task.goal_deg", "joint 3 at 170.000 deg"),
        ("torque_max_Nm = [120, 70, 30]", "torque_max_Nm = [50, 70, 30]", "task.goal_deg",
         "joint 1 needs 56.18 N·m to hold, over its limit 50.00 N·m by 6.18 N·m"),
        ("joint_max_deg = [90, 150, 150]", "joint_max_deg = [-95, 150, 150]", "limits.joint_min_deg", "not below"),
        ("duration_s = 2.0", "duration_s = 0", "task.duration_s", "must be positive"),
        ("start_deg = [-90, 0, 0]", "# no start", "task.start_deg", "missing"),
    ],
)
def test_malformed_file_message(tmp_path, old, new, field, reason):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg and f"'{field}'" in msg and reason in msg, msg


def test_start_in_collision_names_link_and_obstacle(tmp_path):
    path = tmp_path / "collide.toml"
    path.write_text(GOOD.read_text() + '\n[[obstacles]]\nkind = "circle"\ncenter_m = [0.0, -0.5]\nradius_m = 0.05\n')
    with pytest.raises(ScenarioError, match=r"'task.start_deg'.*link 2 touches obstacle 1 \(circle\)"):
        load_scenario(path)


@pytest.mark.parametrize(
    "obstacle, field, reason",
    [
        ('kind = "triangle"', "obstacles[0].kind", "must be one of circle, box, floor"),
        ('kind = "circle"\ncenter_m = [0.5, 0.5]', "obstacles[0].radius_m", "missing"),
        ('kind = "circle"\ncenter_m = [0.5]\nradius_m = 0.1', "obstacles[0].center_m", "must have 2 coordinates"),
        ('kind = "box"\nmin_m = [0.5, 0.5]\nmax_m = [0.4, 0.6]', "obstacles[0].max_m", "must exceed min_m"),
        ('kind = "floor"\nheight_m = -2\ncolour = "red"', "obstacles[0].colour", "unknown key"),
    ],
)
def test_malformed_obstacle(tmp_path, obstacle, field, reason):
    path = tmp_path / "bad_obstacle.toml"
    path.write_text(GOOD.read_text() + f"\n[[obstacles]]\n{obstacle}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert f"'{field}'" in msg and reason in msg, msg


def test_not_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(path)


def test_show_cli_plots(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "shelf.png"
    r = subprocess.run([sys.executable, "-m", "benchmarks.cli", "show", "shelf", "--plot", str(out)],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert "box" in r.stdout and out.stat().st_size > 5000


def test_cli_bad_file_is_one_line(tmp_path):
    import subprocess
    import sys

    path = write_variant(tmp_path, "payload_kg = 5.0", "payload_kg = -5.0")
    r = subprocess.run([sys.executable, "-m", "benchmarks.cli", "show", str(path)],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "'arm.payload_kg': must be >= 0" in r.stderr

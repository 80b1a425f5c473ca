"""Problem families: deterministic generation, feasible scenarios, counted rejections, clear errors, IK.

Oracles: the scenario files are read back by the ordinary loader; feasibility is checked by
test_scenarios.lattice_connects (every lattice edge checked densely, scipy connected
components), not by the generator's lazy search; the IK by forward kinematics.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from test_scenarios import lattice_connects

from benchmarks.families import (
    FamilyError,
    family_from_dict,
    generate_family,
    generate_one,
    list_families,
    load_family,
    write_generation,
)
from benchmarks.scenarios import list_scenarios, load_scenario, read_scenario, scenario_to_toml
from benchmarks.tables import FAMILY_PARAMS_COLUMNS, read_table
from dynamics.arm import PlanarArm
from dynamics.ik import planar_ik

TESTS = Path(__file__).resolve().parent
TINY = TESTS / "families" / "tiny-2r.toml"


def tiny_raw() -> dict:
    with open(TINY, "rb") as fh:
        return tomllib.load(fh)


def files_of(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_shipped_families_listed_and_load():
    assert {"lift-3r", "shelf-3r", "clutter-3r", "lift-4r"} <= set(list_families())
    for name in list_families():
        fam = load_family(name)
        assert fam.name == name and fam.description


def test_same_seed_same_files_other_seed_other_files(tmp_path):
    a, b, c = (generate_family(TINY, 4, seed) for seed in (3, 3, 4))
    write_generation(a, tmp_path / "a")
    write_generation(b, tmp_path / "b")
    write_generation(c, tmp_path / "c")
    fa, fb, fc = files_of(tmp_path / "a"), files_of(tmp_path / "b"), files_of(tmp_path / "c")
    assert len(fa) == 5 and fa == fb  # 4 scenarios + parameters.csv, byte for byte
    assert fa.keys() == fc.keys()
    assert all(fa[k] != fc[k] for k in fa)


def test_a_scenario_depends_on_seed_and_index_only():
    four = generate_family(TINY, 4, 1)
    assert generate_family(TINY, 2, 1).scenarios[1].table == four.scenarios[1].table  # not on the count
    assert generate_one(load_family(TINY), 1, 3).table == four.scenarios[3].table  # not on the others


@pytest.mark.slow
def test_worker_processes_give_the_same_scenarios():
    one, two = generate_family(TINY, 5, 2), generate_family(TINY, 5, 2, jobs=2)
    assert [s.table for s in one.scenarios] == [s.table for s in two.scenarios]


def test_generated_files_load_and_are_feasible(tmp_path):
    gen = generate_family(TINY, 5, 0)
    paths = write_generation(gen, tmp_path)
    params = read_table(tmp_path / "parameters.csv", FAMILY_PARAMS_COLUMNS)
    assert list(params["name"]) == [f"tiny-2r/{i:04d}" for i in range(5)]
    for p, (_, row) in zip(paths, params.iterrows(), strict=True):
        problem = load_scenario(p)  # the ordinary loader: start and goal are checked valid there
        assert problem.name == row["name"]
        assert bool(problem.is_valid(problem.start)) and bool(problem.is_valid(problem.goal))
        assert lattice_connects(problem, 15.0)
        assert np.allclose(np.rad2deg(problem.goal), json.loads(row["goal_deg"]))
        assert row["attempts"] == 1 + sum(json.loads(row["rejections"]).values())
        # the torque limits are the stated fractions of the worst static torque (every outer link horizontal)
        worst = np.cumsum(np.abs(problem.arm.gravity_coefficients())[::-1])[::-1]
        assert np.allclose(problem.tau_max, np.asarray(json.loads(row["torque_fraction"])) * worst, rtol=1e-3)


def test_obstacles_placed_on_the_motion_and_feasible():
    raw = tiny_raw()
    raw["arm"]["link_radius_m"] = 0.02
    raw["task"]["require_detour"] = True
    raw["obstacles"] = [{"kind": ["circle", "box"], "count": {"min": 1, "max": 2}, "at": {"min": 0.3, "max": 0.7},
                         "reach": {"min": 0.6, "max": 1.0}, "radius_m": {"min": 0.04, "max": 0.08},
                         "width_m": 0.1, "height_m": 0.06},
                        {"kind": "floor", "clearance_m": 0.05}]
    gen = generate_family(family_from_dict(raw, "obstacles.toml"), 4, 0)
    for s in gen.scenarios:
        problem = load_scenario_table(s.table)
        assert len(problem.obstacles) in (2, 3) and problem.obstacles[-1].kind == "floor"
        assert not problem.path_valid(np.stack([problem.start, problem.goal]))  # the obstacles matter
        assert lattice_connects(problem, 15.0)
        floor = problem.obstacles[-1]
        low = min(problem.arm.joint_positions(q)[:, 1].min() for q in (problem.start, problem.goal))
        assert floor.height_m == pytest.approx(low - 0.02 - 0.05, abs=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("family", ["clutter-3r", "shelf-3r"])
def test_shipped_obstacle_families_are_feasible_and_blocked(family):
    gen = generate_family(family, 1, 0)
    problem = load_scenario_table(gen.scenarios[0].table)
    assert problem.obstacles
    assert not problem.path_valid(np.stack([problem.start, problem.goal]))  # require_detour: obstacles matter
    assert lattice_connects(problem, load_family(family).check_resolution_deg)


def load_scenario_table(table: dict):
    from benchmarks.scenarios import problem_from_dict

    return problem_from_dict(table, "generated")


def test_rejected_draws_are_counted():
    raw = tiny_raw()
    # the goal is one of two configurations: (0, 0) deg (outstretched) cannot be held, (-90, 0) (hanging) can
    raw["limits"]["torque_fraction"] = 0.5
    raw["task"]["goal"] = {"kind": "joint", "deg": [{"choices": [0, -90]}, 0]}
    fam = family_from_dict(raw, "half.toml")
    arm = PlanarArm([0.5, 0.4], [3, 2], 1.0, 9.81)
    worst = np.cumsum(np.abs(arm.gravity_coefficients())[::-1])[::-1]
    assert np.abs(arm.static_torques(np.deg2rad([0, 0])))[0] > 0.5 * worst[0] * 1.2  # q1 = 0: over the limit
    gen = generate_family(fam, 40, 0)
    rej = gen.rejections
    assert set(rej) == {"goal_invalid"}
    assert sum(rej.values()) == gen.attempts - 40
    assert 15 <= rej["goal_invalid"] <= 75  # each draw is rejected with probability 1/2: mean 40, sd ~9
    for s in gen.scenarios:
        assert s.table["task"]["goal_deg"][0] == -90.0
    assert "rejected" in gen.summary() and "goal invalid" in gen.summary()


BAD = [
    (lambda r: r["arm"].__setitem__("lenghts_m", 0.4), "arm.lenghts_m", "unknown key; valid keys here: arm.links"),
    (lambda r: r["arm"].__setitem__("payload_kg", {"min": 3, "max": 1}), "arm.payload_kg", "range min 3 > max 1"),
    (lambda r: r["arm"].__setitem__("masses_kg", [3.0]), "arm.masses_kg", "must have 2 entries"),
    (lambda r: r["arm"].__setitem__("payload_kg", {"min": -1, "max": 1}), "arm.payload_kg.min", "must be >= 0"),
    (lambda r: r["task"]["goal"].__setitem__("elbow", "left"), "task.goal.elbow", "must be one of up, down"),
    (lambda r: r["task"].__setitem__("start", {"kind": "pose"}), "task.start.kind", "must be one of joint, tip"),
    (lambda r: r.__setitem__("obstacles", [{"kind": "circle", "count": 2}]), "obstacles[0].radius_m",
     "missing (required)"),
    (lambda r: r.__setitem__("obstacles", [{"kind": "circle", "radius_m": 0.1, "at": 2}]), "obstacles[0].at",
     "must be within [0, 1]"),
    (lambda r: r["limits"].__setitem__("joint_min_deg", {"min": -90, "max": 100}), "limits.joint_min_deg",
     "every minimum must stay below every maximum"),
]


@pytest.mark.parametrize(("edit", "field", "reason"), BAD)
def test_bad_family_files_name_file_field_and_reason(tmp_path, edit, field, reason):
    raw = tiny_raw()
    edit(raw)
    path = tmp_path / "bad.toml"
    path.write_text(scenario_like_toml(raw))
    with pytest.raises(FamilyError) as e:
        load_family(path)
    msg = str(e.value)
    assert str(path) in msg and f"field '{field}'" in msg and reason in msg, msg


def scenario_like_toml(raw: dict) -> str:
    """TOML text of a family table (inline tables for dicts)."""
    def v(x):
        if isinstance(x, dict):
            return "{ " + ", ".join(f"{k} = {v(y)}" for k, y in x.items()) + " }"
        if isinstance(x, list):
            return "[" + ", ".join(v(y) for y in x) + "]"
        if isinstance(x, str):
            return json.dumps(x)
        if isinstance(x, bool):
            return "true" if x else "false"
        return repr(x)

    lines = [f"{k} = {v(x)}" for k, x in raw.items() if not isinstance(x, dict) and k != "obstacles"]
    for k, x in raw.items():
        if isinstance(x, dict):
            lines += [f"[{k}]"] + [f"{kk} = {v(y)}" for kk, y in x.items()]
    for ob in raw.get("obstacles", []):
        lines += ["[[obstacles]]"] + [f"{kk} = {v(y)}" for kk, y in ob.items()]
    return "\n".join(lines) + "\n"


def test_every_draw_infeasible_is_a_clear_error_after_max_attempts(tmp_path):
    raw = tiny_raw()
    raw["limits"]["torque_fraction"] = 0.01
    raw["max_attempts"] = 25
    path = tmp_path / "weak.toml"
    path.write_text(scenario_like_toml(raw))
    with pytest.raises(FamilyError) as e:
        generate_family(path, 3, 0)
    msg = str(e.value)
    assert str(path) in msg and "no feasible draw for scenario 0" in msg and "max_attempts = 25" in msg
    assert "goal invalid 25" in msg and "torque_fraction" in msg


def test_unknown_family_lists_the_shipped_ones():
    with pytest.raises(FamilyError, match="shipped families: clutter-3r"):
        load_family("no-such-family")


def test_planar_ik_against_forward_kinematics():
    rng = np.random.default_rng(0)
    for n in (2, 3, 4):
        L = rng.uniform(0.2, 0.5, n)
        for _ in range(20):
            q = rng.uniform(-2.5, 2.5, n)
            arm = PlanarArm(L, np.ones(n), 0.0, 9.81)
            pts = arm.joint_positions(q)
            phi = np.cumsum(q)
            for sign in (1, -1):
                sol = planar_ik(L, pts[-1], phi[2:], sign)
                assert sol is not None
                got = arm.joint_positions(sol)
                np.testing.assert_allclose(got[-1], pts[-1], atol=1e-9)
                np.testing.assert_allclose(np.cos(np.cumsum(sol)[2:] - phi[2:]), 1.0, atol=1e-9)
                assert sign * sol[1] >= -1e-12
    assert planar_ik([0.5, 0.4], [1.0, 0.0]) is None  # out of reach


@pytest.mark.parametrize("name", list_scenarios())
def test_scenario_to_toml_reads_back_equal(name):
    raw, _ = read_scenario(name)
    assert tomllib.loads(scenario_to_toml(raw, comment="a\nb")) == raw


def test_generate_command_and_show(tmp_path, capsys):
    from benchmarks.cli import main

    out = tmp_path / "gen"
    assert main(["generate", str(TINY), "--count", "3", "--seed", "5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 scenarios of family 'tiny-2r' (seed 5)" in text and "draws" in text
    assert sorted(p.name for p in out.iterdir()) == ["parameters.csv", "tiny-2r-0000.toml", "tiny-2r-0001.toml",
                                                     "tiny-2r-0002.toml"]
    assert main(["show", str(out / "tiny-2r-0001.toml")]) == 0
    assert "tiny-2r/0001" in capsys.readouterr().out
    assert main(["generate", "nope", "--count", "1", "--out", str(out)]) == 2
    assert "unknown family 'nope'" in capsys.readouterr().err

"""Problem validity, clearance and the static objective against brute-force references."""

from __future__ import annotations

import geometry_oracle as oracle
import numpy as np
import pytest
from scipy.integrate import quad

from benchmarks.scenarios import load_scenario
from dynamics import PlanarArm
from planners.problem import Problem
from planners.problem.obstacles import Box, Circle, Floor


def brute_segment_distance(ob, a, b, samples=20001):
    """Signed distance by dense sampling of the segment (the obstacle's own point distance)."""
    t = np.linspace(0, 1, samples)[:, None]
    p = a + t * (b - a)
    if isinstance(ob, Circle):
        d = np.linalg.norm(p - np.asarray(ob.center_m), axis=1) - ob.radius_m
    elif isinstance(ob, Box):
        lo, hi = np.asarray(ob.min_m), np.asarray(ob.max_m)
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(p - c) - h
        d = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    else:
        d = p[:, 1] - ob.height_m
    return d.min()


@pytest.mark.parametrize("ob", [Circle((0.3, 0.1), 0.2), Box((-0.2, 0.1), (0.4, 0.3)), Floor(-0.5)])
def test_segment_distance_matches_dense_sampling(ob):
    rng = np.random.default_rng(1)
    a = rng.uniform(-1, 1, (300, 2))
    b = rng.uniform(-1, 1, (300, 2))
    ours = ob.segment_distance(a, b)
    ref = np.array([brute_segment_distance(ob, a[i], b[i]) for i in range(len(a))])
    np.testing.assert_allclose(ours, ref, atol=2e-4)
    assert np.any(ours < 0) and np.any(ours > 0)


def problem_with(obstacles=(), **kw) -> Problem:
    arm = PlanarArm([0.4, 0.35, 0.25], [4, 3, 2], 5.0)
    base = dict(q_min=np.deg2rad([-90, -150, -150]), q_max=np.deg2rad([90, 150, 150]), tau_max=[120, 70, 30],
                start=np.deg2rad([-90, 0, 0]), goal=np.deg2rad([60, -30, 30]), obstacles=obstacles)
    base.update(kw)
    return Problem(arm, **base)


def test_is_valid_parts_and_batch_shape():
    p = problem_with((Circle((0.7, 0.0), 0.1),), link_radius_m=0.02)
    q = np.deg2rad([[0, 0, 0], [-90, 0, 0], [95, 0, 0], [0, 90, 0]])
    assert p.in_bounds(q).tolist() == [True, True, False, True]
    assert p.torque_ok(q).tolist() == [True, True, True, True]
    assert p.collision_free(q).tolist() == [False, True, True, True]
    assert p.is_valid(q).tolist() == [False, True, False, True]
    assert p.is_valid(np.zeros((4, 5, 3))).shape == (4, 5)
    heavy = problem_with(tau_max=[60, 70, 30])
    assert not heavy.torque_ok(np.zeros(3)) and "joint 1 needs" in heavy.invalid_reason(np.zeros(3))


def test_clearance_is_signed_distance_with_link_radius():
    p = problem_with((Circle((0.0, -1.2), 0.1),), link_radius_m=0.03)
    hanging = np.deg2rad([-90, 0, 0])  # tip at (0, -1)
    assert p.clearance(hanging) == pytest.approx(0.2 - 0.1 - 0.03)
    assert p.clearance(np.zeros(3)) > 0.5
    assert problem_with().clearance(hanging) == np.inf


def test_motion_valid_catches_thin_obstacle_between_valid_ends():
    p = problem_with((Circle((0.7, 0.0), 0.02),))
    qa, qb = np.deg2rad([-20, 0, 0]), np.deg2rad([20, 0, 0])  # sweeps through the obstacle
    assert p.is_valid(qa) and p.is_valid(qb)
    assert not p.motion_valid(qa, qb)
    assert p.motion_valid(qa, np.deg2rad([-10, 0, 0]))
    # the independent oracle (shapely at 0.01 deg) agrees on both
    rep = oracle.motion_report(p, np.stack([qa, qa]), np.stack([qb, np.deg2rad([-10, 0, 0])]))
    assert rep["valid"].tolist() == [False, True]


def test_path_static_cost_converges_to_exact_and_quadrature():
    rng = np.random.default_rng(2)
    p = problem_with(torque_weight=[1.0, 2.0, 0.5], length_weight=4.0)
    for _ in range(5):
        qa, qb = rng.uniform(-1.5, 1.5, (2, 3))
        exact = float(p.segment_static_cost_exact(qa, qb))
        L = np.linalg.norm(qb - qa)
        ref, _ = quad(lambda s, qa=qa, qb=qb, L=L: float(p.static_cost_rate(qa + s * (qb - qa))) * L,
                      0, 1, epsabs=1e-12, epsrel=1e-13)
        assert exact == pytest.approx(ref, rel=1e-11)
        trap = p.path_static_cost(np.stack([qa, qb]))
        # trapezoid error bound: h^2/12 * max|c''| * L, with pieces h <= 0.5 deg: relative 1e-4 is generous
        assert trap == pytest.approx(exact, rel=1e-4)
        fine = p.replace(cost_step_rad=1e-4).path_static_cost(np.stack([qa, qb]))
        assert fine == pytest.approx(exact, rel=1e-8)


def test_path_static_cost_does_not_depend_on_waypoint_density():
    p = load_scenario("thesis-lift")
    coarse = np.stack([p.start, p.goal])
    dense = p.start + np.linspace(0, 1, 37)[:, None] * (p.goal - p.start)
    assert p.path_static_cost(coarse) == pytest.approx(p.path_static_cost(dense), rel=1e-6)


def test_hanging_arm_has_zero_static_cost_rate():
    p = problem_with()
    assert p.static_cost_rate(np.deg2rad([-90, 0, 0])) == pytest.approx(0, abs=1e-20)
    assert p.static_cost_rate(np.zeros(3)) == pytest.approx(np.sum(p.arm.static_torques(np.zeros(3)) ** 2))


def test_problem_rejects_bad_shapes():
    with pytest.raises(ValueError, match="tau_max must have 3 entries"):
        problem_with(tau_max=[1, 2])


def test_clearance_without_depth_has_the_same_sign():
    p = load_scenario("shelf")
    rng = np.random.default_rng(3)
    q = rng.uniform(p.q_min, p.q_max, (4000, 3))
    deep, cheap = p.link_clearances(q), p.link_clearances(q, depth=False)
    assert np.any(deep < 0) and np.any(deep > 0)
    np.testing.assert_array_equal(deep > 0, cheap > 0)
    np.testing.assert_allclose(cheap[deep > 0], deep[deep > 0])

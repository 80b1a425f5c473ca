"""The certified motion check (planners/problem/motion.py) against an independent oracle.

The oracle (tests/geometry_oracle.py) is shapely geometry and ERRATA's printed static torques,
sampled at 0.01 deg along every motion. Soundness: every motion the check certifies is valid at
every oracle sample, every witness it gives is invalid under the oracle. Completeness up to the
stated tolerance: a motion the oracle finds valid is rejected only with a witness the oracle
confirms (a cut between its samples) or within the tolerance of a contact or a limit.
"""

from __future__ import annotations

import geometry_oracle as oracle
import numpy as np
import pytest
from scipy.optimize import brentq

from benchmarks.scenarios import load_scenario
from planners.problem.motion import BELOW_TOLERANCE, INVALID, TOL_M, TOL_NM, VALID, sampled_motion_valid_reference
from planners.problem.obstacles import Box, Circle, Floor

BOARD = Box((0.45, 0.2), (0.95, 0.205))  # a 5 mm board


def board_problem(link_radius: float):
    """shelf's arm among a 5 mm board, a box with reachable corners, a disc and the floor."""
    p = load_scenario("shelf")
    return p.replace(obstacles=(BOARD, Box((-0.65, -0.55), (-0.35, -0.25)), Circle((-0.3, 0.55), 0.06),
                                Floor(-1.05)), link_radius_m=link_radius, name=f"boards-r{link_radius}")


def torque_problem():
    """thesis-lift with every torque limit at the 60th percentile of |tau_j| over the joint box."""
    p = load_scenario("thesis-lift")
    q = np.random.default_rng(9).uniform(p.q_min, p.q_max, (20000, 3))
    tau = np.abs(oracle.errata_static_torques(p, q))
    return p.replace(tau_max=np.percentile(tau, 60, axis=0), name="torque-60pct")


def near_motions(problem, rng, count: int, near, max_deg: float):
    """``count`` motions from valid configurations selected by ``near(q)`` (a boolean mask), in random
    directions, inf-norm length uniform in [0.02, max_deg] deg, clipped into the joint box.

    The selection only picks where to look (it may use liftbench's fast functions); the oracle judges."""
    q = rng.uniform(problem.q_min, problem.q_max, (200 * count, problem.n))
    q = q[near(q)]
    q = q[:4 * count]
    q = q[oracle.valid(problem, q)][:count]
    assert len(q) == count, "not enough configurations near the obstacles / limits"
    d = rng.normal(size=q.shape)
    d /= np.max(np.abs(d), axis=1, keepdims=True)
    length = np.deg2rad(rng.uniform(0.02, max_deg, (count, 1)))
    return q, np.clip(q + length * d, problem.q_min, problem.q_max)


@pytest.mark.parametrize("radius", [0.0, 0.02])
def test_certified_motions_near_boards_and_corners_are_valid(radius):
    problem = board_problem(radius)
    rng = np.random.default_rng(int(radius * 1000) + 1)
    qa, qb = near_motions(problem, rng, 1000, lambda q: problem.clearance(q) < 0.03, 1.0)
    verdict, rep = oracle.check_motions(problem, qa, qb)
    # both outcomes are exercised: motions certified, and motions from a valid start that collide
    assert 0.3 < np.mean(verdict == VALID) < 0.98
    assert np.sum((verdict == INVALID) & ~rep["valid"]) > 20


def test_certified_motions_near_torque_limits_are_valid():
    problem = torque_problem()
    rng = np.random.default_rng(5)
    qa, qb = near_motions(problem, rng, 1000, lambda q: np.abs(oracle.torque_margins(problem, q) - 1.0) < 1.0, 2.0)
    verdict, rep = oracle.check_motions(problem, qa, qb)
    assert 0.3 < np.mean(verdict == VALID) < 0.98
    assert np.sum((verdict == INVALID) & ~rep["valid"]) > 20


@pytest.mark.slow
@pytest.mark.parametrize("which", ["boards", "torques"])
def test_longer_motions_against_the_oracle(which):
    problem = board_problem(0.02) if which == "boards" else torque_problem()
    rng = np.random.default_rng(11)
    near = ((lambda q: problem.clearance(q) < 0.08) if which == "boards"
            else (lambda q: np.abs(oracle.torque_margins(problem, q) - 2.5) < 2.5))
    qa, qb = near_motions(problem, rng, 3000, near, 8.0)
    verdict, _ = oracle.check_motions(problem, qa, qb)
    assert 0.1 < np.mean(verdict == VALID) < 0.98


def corner_cut(penetration_m: float = 5e-5):
    """A motion of joint 1 alone (the folded arm turns rigidly about the base) whose tip cap clips the
    shelf board's near corner by ``penetration_m`` at one instant, with both ends clear.

    The board's corner (0.45, 0.2) is its point nearest the base. Joints 2 and 3 are set so that the
    tip is the arm's farthest point, at distance |corner| - link radius + penetration from the base;
    turning joint 1 sweeps the tip across the corner's direction.
    """
    p = load_scenario("shelf")
    corner = np.array(p.obstacles[0].min_m)
    R = np.linalg.norm(corner) - p.link_radius_m + penetration_m
    L = np.asarray(p.arm.lengths)
    q2 = np.deg2rad(120.0)

    def tip_radius(q3: float) -> float:
        return abs(L[0] + L[1] * np.exp(1j * q2) + L[2] * np.exp(1j * (q2 + q3))) - R

    q3 = brentq(tip_radius, 0.0, np.deg2rad(90.0), xtol=1e-15)
    tip = L[0] + L[1] * np.exp(1j * q2) + L[2] * np.exp(1j * (q2 + q3))  # with q1 = 0
    q1 = np.arctan2(corner[1], corner[0]) - np.angle(tip)
    star = np.array([q1, q2, q3])
    qa, qb = star - np.deg2rad([0.35, 0, 0]), star + np.deg2rad([0.6, 0, 0])  # 0.95 deg: one 1-deg step
    return p, qa, qb, star


def test_a_corner_cut_between_valid_samples_is_rejected():
    problem, qa, qb, star = corner_cut()
    ends = np.stack([qa, qb])
    assert np.all(oracle.valid(problem, ends)) and np.all(problem.is_valid(ends))
    # the old 1-degree sampler checks only the two ends of this motion and accepts it ...
    assert bool(sampled_motion_valid_reference(problem, qa, qb))
    # ... but the oracle finds the clip, as deep as constructed
    pts, _ = oracle.motion_samples(qa[None], qb[None])
    c = oracle.clearances(problem, pts)
    assert c.min() == pytest.approx(-5e-5, abs=2e-6) and c[0] > 0 and c[-1] > 0
    assert oracle.clearances(problem, star[None])[0] == pytest.approx(-5e-5, abs=1e-9)
    # the certified check rejects it with a witness the oracle confirms
    verdict, s = problem.motion_verdicts(qa, qb)
    assert int(verdict) == INVALID
    assert not oracle.valid(problem, (qa + float(s) * (qb - qa))[None])[0]
    assert not problem.motion_valid(qa, qb) and not problem.path_valid(np.stack([qa, qb]))
    reason = problem.motion_invalid_reason(qa, qb)
    assert "link 3 touches obstacle 1 (box)" in reason and "deg" in reason


def test_a_grazing_pass_is_below_tolerance_and_a_clear_one_certified():
    """Closer than TOL_M / 2: conservatively invalid, with its witness; farther: certified."""
    problem, qa, qb, _ = corner_cut(-0.2 * TOL_M)  # the tip passes 0.2 um clear of the corner
    assert np.all(oracle.clearances(problem, oracle.motion_samples(qa[None], qb[None])[0]) > 0)
    verdict, s = problem.motion_verdicts(qa, qb)
    assert int(verdict) == BELOW_TOLERANCE
    w = qa + float(s) * (qb - qa)
    assert 0 < oracle.clearances(problem, w[None])[0] <= TOL_M / 2
    assert "not certified" in problem.motion_invalid_reason(qa, qb)
    for clear in (0.55 * TOL_M, 1e-3):  # above TOL_M / 2 everywhere: certified
        problem, qa, qb, _ = corner_cut(-clear)
        assert bool(problem.motion_valid(qa, qb)), clear


def test_zero_length_and_bounds():
    problem = board_problem(0.02)
    q = problem.start
    assert bool(problem.motion_valid(q, q)) == bool(problem.is_valid(q))
    out = q.copy()
    out[0] = problem.q_min[0] - 1e-6
    verdict, s = problem.motion_verdicts(q, out)
    assert int(verdict) == INVALID and float(s) == 1.0
    assert TOL_NM > 0 and TOL_M > 0


@pytest.mark.parametrize("half_deg", [1.0, 4.0, 12.0])
def test_a_motion_over_the_torque_peak_is_judged_by_the_peak(half_deg):
    """One link, tau = k cos q: the motion -d -> +d passes the peak k at q = 0, between two ends of
    torque k cos d. With tau_max just above the peak the motion is valid (certified: the second-order
    test needs only min(end margins) > k (2 d)^2 / 8 >= k (1 - cos d), the dip below the chord);
    just below the peak it is invalid at q = 0, and must not be certified however valid its ends."""
    from dynamics.arm import PlanarArm
    from planners.problem import Problem

    arm = PlanarArm([0.6], [2.0], payload=1.0)
    k = float(arm.gravity_coefficients()[0])
    d = np.deg2rad(half_deg)
    qa, qb = np.array([[-d]]), np.array([[d]])
    dip = 1.0 - np.cos(d)  # (peak - ends) / k
    for limit, expect in ((1 + 1e-6, True), (1 + 1e-3, True), (1 - 0.5 * dip, False), (1 - 1e-3 * dip, False)):
        p = Problem(arm=arm, q_min=np.deg2rad([-90]), q_max=np.deg2rad([90]), tau_max=np.array([k * limit]),
                    start=np.deg2rad([-80.0]), goal=np.deg2rad([70.0]), name="peak")
        assert bool(p.is_valid(qa)[0]) and bool(p.is_valid(qb)[0])  # both ends are valid
        assert bool(p.motion_valid(qa, qb)[0]) is expect, (half_deg, limit)


@pytest.mark.parametrize("which", ["boards", "torque"])
def test_the_check_from_known_end_margins_equals_the_whole_check(which):
    """``motion_rows_ends`` (the lattice's check, the ends' margins computed once per node) gives every
    verdict and witness of ``motion_rows`` (which evaluates the ends itself), bit for bit, on motions
    near boards, corners and torque limits, ends out of bounds and invalid ends included."""
    from planners.problem.motion import margin_rows, motion_rows, motion_rows_ends

    p = board_problem(0.01) if which == "boards" else torque_problem()
    rng = np.random.default_rng(21)
    qa, qb = near_motions(p, rng, 600, lambda q: np.ones(len(q), bool), 8.0)
    qa = np.concatenate([qa, rng.uniform(p.q_min - 0.1, p.q_max + 0.1, (300, p.n))])  # invalid and outside ends too
    qb = np.concatenate([qb, rng.uniform(p.q_min - 0.1, p.q_max + 0.1, (300, p.n))])
    d = p.validity_data()
    m = len(qa)
    ref_v, ref_w = np.empty(m, np.int8), np.empty(m)
    motion_rows(d.consts, d.kabs, d.lengths, d.lo, d.hi, qa, qb, d.tol_m, d.tol_nm, ref_v, ref_w)
    ends = np.concatenate([qa, qb])
    TM, CM, OK = np.empty(ends.shape), np.empty(ends.shape), np.empty(2 * m, np.uint8)
    margin_rows(d.consts, ends, TM, CM, OK)
    v, w = np.empty(m, np.int8), np.empty(m)
    ia = np.arange(m, dtype=np.int64)
    motion_rows_ends(d.consts, d.kabs, d.lengths, d.lo, d.hi, qa, qb, TM, CM, OK, ia, ia + m, d.tol_m, d.tol_nm,
                     v, w)
    assert np.array_equal(v, ref_v) and np.array_equal(w, ref_w)
    assert {VALID, INVALID} <= set(v.tolist())

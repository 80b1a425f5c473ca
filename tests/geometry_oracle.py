"""An independent validity oracle for 3-link arms, for the tests of the certified motion check.

Nothing here calls liftbench's validity code: link positions by plain forward kinematics,
collisions by ``shapely`` (exact distances between each link segment and each box or
circle centre; the link radius and circle radius subtracted; the floor in closed form), and
static torques by the closed form printed in ERRATA.md sec. 4 (copied here: the tests must not
read /work/shared):

    tau1 = g [ (m1/2 + m2 + m3 + M) l1 c1 + (m2/2 + m3 + M) l2 c12 + (m3/2 + M) l3 c123 ]
    tau2 = g [ (m2/2 + m3 + M) l2 c12 + (m3/2 + M) l3 c123 ]
    tau3 = g (m3/2 + M) l3 c123

Motions are sampled at ``STEP_RAD`` (0.01 deg, inf-norm), both ends included.
"""

from __future__ import annotations

import numpy as np
import shapely

STEP_RAD = float(np.deg2rad(0.01))


def errata_static_torques(problem, q: np.ndarray) -> np.ndarray:
    """ERRATA sec. 4 for a 3-link arm; q (m, 3) -> (m, 3), N·m."""
    arm = problem.arm
    assert arm.n == 3, "the printed closed form is for 3 links"
    (l1, l2, l3), (m1, m2, m3), M, g = arm.lengths, arm.masses, arm.payload, arm.gravity
    c1 = np.cos(q[:, 0])
    c12 = np.cos(q[:, 0] + q[:, 1])
    c123 = np.cos(q[:, 0] + q[:, 1] + q[:, 2])
    t3 = g * (m3 / 2 + M) * l3 * c123
    t2 = g * ((m2 / 2 + m3 + M) * l2 * c12 + (m3 / 2 + M) * l3 * c123)
    t1 = g * ((m1 / 2 + m2 + m3 + M) * l1 * c1 + (m2 / 2 + m3 + M) * l2 * c12 + (m3 / 2 + M) * l3 * c123)
    return np.stack([t1, t2, t3], axis=1)


def joint_points(problem, q: np.ndarray) -> np.ndarray:
    """Base, joints and tip, (m, 4, 2), m: forward kinematics written out."""
    L = np.asarray(problem.arm.lengths)
    phi = np.cumsum(q, axis=1)
    steps = np.stack([L * np.cos(phi), L * np.sin(phi)], axis=-1)
    return np.concatenate([np.zeros((len(q), 1, 2)), np.cumsum(steps, axis=1)], axis=1)


def clearances(problem, q: np.ndarray) -> np.ndarray:
    """Smallest clearance of any thickened link to any obstacle, (m,), m (inf without obstacles)."""
    out = np.full(len(q), np.inf)
    if not problem.obstacles:
        return out
    pts = joint_points(problem, q)
    r = problem.link_radius_m
    for i in range(problem.n):
        segs = shapely.linestrings(np.stack([pts[:, i], pts[:, i + 1]], axis=1))
        for ob in problem.obstacles:
            if ob.kind == "box":
                d = shapely.distance(segs, shapely.box(*ob.min_m, *ob.max_m))
            elif ob.kind == "circle":
                d = shapely.distance(segs, shapely.Point(*ob.center_m)) - ob.radius_m
            elif ob.kind == "floor":
                d = np.minimum(pts[:, i, 1], pts[:, i + 1, 1]) - ob.height_m
            else:
                raise ValueError(ob.kind)
            out = np.minimum(out, d - r)
    return out


def torque_margins(problem, q: np.ndarray) -> np.ndarray:
    """Smallest tau_max_j - |tau_j| over the joints, (m,), N·m."""
    return np.min(problem.tau_max - np.abs(errata_static_torques(problem, q)), axis=1)


def valid(problem, q: np.ndarray, clear: np.ndarray | None = None) -> np.ndarray:
    """The oracle's validity of configurations (m, 3): bounds, torques, collisions (``clear``: their
    :func:`clearances`, when already computed)."""
    inside = np.all((q >= problem.q_min - 1e-12) & (q <= problem.q_max + 1e-12), axis=1)
    clear = clearances(problem, q) if clear is None else clear
    return inside & (torque_margins(problem, q) >= 0) & (clear > 0)


def motion_samples(qa: np.ndarray, qb: np.ndarray, step: float = STEP_RAD) -> tuple[np.ndarray, np.ndarray]:
    """Points of the motions qa -> qb ((m, 3) each) at most ``step`` apart (inf-norm), ends included:
    (points (P, 3), index of the motion of each point (P,))."""
    steps = np.maximum(np.ceil(np.max(np.abs(qb - qa), axis=1) / step), 1).astype(int)
    idx = np.repeat(np.arange(len(qa)), steps + 1)
    t = np.concatenate([np.arange(k + 1) / k for k in steps])
    return qa[idx] + t[:, None] * (qb - qa)[idx], idx


def motion_report(problem, qa: np.ndarray, qb: np.ndarray) -> dict[str, np.ndarray]:
    """Per motion: all samples valid, smallest clearance (m) and torque margin (N·m) over the samples."""
    pts, idx = motion_samples(qa, qb)
    m = len(qa)
    c = clearances(problem, pts)
    ok = valid(problem, pts, c)
    all_ok = np.ones(m, dtype=bool)
    np.logical_and.at(all_ok, idx, ok)
    clear = np.full(m, np.inf)
    np.minimum.at(clear, idx, c)
    marg = np.full(m, np.inf)
    np.minimum.at(marg, idx, torque_margins(problem, pts))
    return {"valid": all_ok, "clearance": clear, "torque_margin": marg}


def check_motions(problem, qa, qb):
    """Assert what the certified check promises, against this oracle; returns (verdicts, oracle report).

    Soundness: every certified motion is valid at every oracle sample, every witness is invalid.
    Completeness: a motion valid at every sample is rejected only with a witness (a cut between two
    samples) or below the tolerance, where the oracle's samples come close to a contact or limit.
    """
    from planners.problem.motion import BELOW_TOLERANCE, INVALID, VALID

    verdict, s = problem.motion_verdicts(qa, qb)
    rep = motion_report(problem, qa, qb)
    cert = verdict == VALID
    assert np.all(rep["valid"][cert]), f"{np.sum(~rep['valid'][cert])} certified motions are invalid"
    witness = qa + s[:, None] * (qb - qa)
    bad = verdict == INVALID
    assert not np.any(valid(problem, witness[bad])), "a witness is valid under the oracle"
    missed = ~cert & rep["valid"]  # rejected although every oracle sample is valid
    for k in np.flatnonzero(missed):
        if verdict[k] == INVALID:
            continue  # the witness (checked above) lies between two oracle samples
        assert verdict[k] == BELOW_TOLERANCE
        # the oracle's own samples come within a sample spacing of the contact or the limit
        assert rep["clearance"][k] < 1e-3 or rep["torque_margin"][k] < 1e-2, k
    return verdict, rep

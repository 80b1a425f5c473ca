"""Local repair of a near-valid path: push the points of its invalid segments back into the valid set.

A path descended from a grid value function (``fast_marching``) follows the optimum, which
hugs the boundary of the valid set around an obstacle's corner; between the grid's nodes it can
cut that corner by a few millimetres (shelf at 2 deg: link 3 up to 4.5 mm into the board over
6 of 444 segments). Rather than discard it, :func:`repair_path` moves only the points of the
segments the certified check rejects:

1. every such point (start and goal excepted) whose margin G(q) is below ``target`` is pushed
   along grad G (central differences, step ``FD_STEP_RAD``) by Newton steps on G = target,
   staying inside the joint bounds;
2. every segment still rejected gets its midpoint, pushed the same way;

and repeats, so the rejected stretch is resampled ever finer until each of its segments is a
certified valid motion (``problem.motion_valid``), or gives up after ``max_rounds``.

The margin is the smallest of the links' signed clearances (penetration depth inside a box)
over the arm's reach, and of the relative static torque margins (tau_max - |tau|) / tau_max:
dimensionless, continuous, and positive only where the configuration is valid. The repaired
path is at most the pushes' size away from the original one, so its cost changes by
O(depth); it is certified like any other path by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.problem import Problem

FD_STEP_RAD = 1e-6  # central differences of the margin: smooth pieces, errors ~1e-12 in G
PUSH_TARGET_M = 1e-3  # clearance a pushed point gets (and 1e-3 relative torque margin)
PUSH_ITERATIONS = 12


@dataclass
class RepairResult:
    """A repaired path and what it took.

    Attributes:
        path: (k, n) rad, or None when the repair gave up.
        rounds: resampling rounds used; pushed: points moved; inserted: midpoints added.
        message: why it gave up ('' on success).
    """

    path: np.ndarray | None
    rounds: int
    pushed: int
    inserted: int
    message: str = ""


def supports_repair(problem: Problem) -> bool:
    """The margin is built from the problem's own torque and clearance functions: not for overridden validity."""
    return type(problem).is_valid is Problem.is_valid


def margins(problem: Problem, q: np.ndarray) -> np.ndarray:
    """G(q), dimensionless (see the module docstring); (..., n) -> (...). Positive means valid (inside bounds)."""
    q = np.asarray(q, dtype=float)
    tau = problem.arm.static_torques(q)
    g = np.min((problem.tau_max - np.abs(tau)) / problem.tau_max, axis=-1)
    if problem.obstacles:
        reach = float(np.sum(problem.arm.lengths))
        g = np.minimum(g, np.min(problem.link_clearances(q, depth=True), axis=-1) / reach)
    return g


def push_points(problem: Problem, q: np.ndarray, target: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Move each configuration of q ((m, n)) whose margin is below ``target`` until it reaches it.

    Returns (moved q, (m,) bool: which were moved). A point whose gradient vanishes stays.
    """
    q = np.array(q, dtype=float, copy=True).reshape(-1, problem.n)
    reach = float(np.sum(problem.arm.lengths))
    tgt = float(target) if target is not None else min(PUSH_TARGET_M / reach, PUSH_TARGET_M)
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    moved = np.zeros(len(q), dtype=bool)
    n = problem.n
    eye = np.eye(n) * FD_STEP_RAD
    for _ in range(PUSH_ITERATIONS):
        g = margins(problem, q)
        low = g < tgt
        if not low.any():
            break
        qs = q[low]
        probe = np.clip(np.concatenate([qs[:, None, :] + eye, qs[:, None, :] - eye], axis=1), lo, hi)
        gp = margins(problem, probe)  # (m, 2n)
        span = probe[:, :n, :] - probe[:, n:, :]
        width = np.einsum("mii->mi", span)
        grad = np.where(width > 0, (gp[:, :n] - gp[:, n:]) / np.where(width > 0, width, 1.0), 0.0)
        # at a joint bound, a component pointing out of the box cannot be followed
        grad = np.where((qs >= hi) & (grad > 0) | (qs <= lo) & (grad < 0), 0.0, grad)
        gg = np.sum(grad * grad, axis=1)
        ok = gg > 0
        step = np.where(ok, (tgt - g[low]) * 1.25 / np.where(ok, gg, 1.0), 0.0)  # 25 % past the target
        q[low] = np.clip(qs + step[:, None] * grad, lo, hi)
        moved[np.flatnonzero(low)[ok]] = True
    return q, moved


def repair_path(problem: Problem, path: np.ndarray, max_rounds: int = 10) -> RepairResult:
    """Make ``path`` ((k, n), start and goal valid) certified valid by local pushes and midpoints (module docstring)."""
    P = np.array(path, dtype=float, copy=True)
    pushed = inserted = 0
    for r in range(max_rounds):
        ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
        if ok.all():
            return RepairResult(P, r, pushed, inserted)
        bad = np.flatnonzero(~ok)
        ends = np.unique(np.concatenate([bad, bad + 1]))
        ends = ends[(ends > 0) & (ends < len(P) - 1)]
        if ends.size:
            P[ends], mv = push_points(problem, P[ends])
            pushed += int(mv.sum())
        ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
        bad = np.flatnonzero(~ok)
        if bad.size:
            mids, _ = push_points(problem, 0.5 * (P[bad] + P[bad + 1]))
            P = np.insert(P, bad + 1, mids, axis=0)
            inserted += int(bad.size)
    ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
    if ok.all():
        return RepairResult(P, max_rounds, pushed, inserted)
    return RepairResult(None, max_rounds, pushed, inserted,
                        f"{int((~ok).sum())} segments still invalid after {max_rounds} rounds of local repair")


def relax_path(problem: Problem, path: np.ndarray, step_rad: float, rounds: int = 30,
               window: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Lower the exact static cost of ``path`` by moving interior points, each move checked.

    An elastic band: in alternate half-rounds the even, then the odd interior points (so that
    no two moved points share a segment) each try a move of ``step_rad``, ``step_rad`` / 4 or
    ``step_rad`` / 16 against the finite-difference gradient of the cost of their two
    segments (exact closed form), and keep the longest one that lowers that cost while both
    segments stay certified valid motions. The total cost therefore never rises. ``window``:
    (k,) bool, the points allowed to move (default all interior ones). Returns (path, moves kept).
    """
    P = np.array(path, dtype=float, copy=True)
    k, n = P.shape
    if k < 3:
        return P, 0
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    free = np.zeros(k, dtype=bool)
    free[1:-1] = True
    if window is not None:
        free &= np.asarray(window, dtype=bool)
    eye = np.eye(n) * FD_STEP_RAD
    seg = problem.segment_static_cost_exact
    kept = 0
    for _ in range(rounds):
        moved_round = 0
        for parity in (0, 1):
            idx = np.flatnonzero(free & (np.arange(k) % 2 == parity))
            if idx.size == 0:
                continue
            a, q, b = P[idx - 1], P[idx], P[idx + 1]
            c0 = seg(a, q) + seg(q, b)
            probe = np.concatenate([q[:, None, :] + eye, q[:, None, :] - eye], axis=1)  # (m, 2n, n)
            cp = seg(a[:, None, :], probe) + seg(probe, b[:, None, :])
            grad = (cp[:, :n] - cp[:, n:]) / (2 * FD_STEP_RAD)
            gn = np.linalg.norm(grad, axis=1)
            d = -grad / np.where(gn > 0, gn, 1.0)[:, None]
            done = gn <= 0
            best = q.copy()
            for s in (step_rad, step_rad / 4, step_rad / 16):
                trial = np.clip(q + s * d, lo, hi)
                better = ~done & (seg(a, trial) + seg(trial, b) < c0)
                if not better.any():
                    continue
                j = np.flatnonzero(better)
                ok = (np.asarray(problem.motion_valid(a[j], trial[j]), dtype=bool)
                      & np.asarray(problem.motion_valid(trial[j], b[j]), dtype=bool))
                best[j[ok]] = trial[j[ok]]
                done[j[ok]] = True
            m = np.any(best != q, axis=1)
            P[idx[m]] = best[m]
            moved_round += int(m.sum())
        kept += moved_round
        if moved_round == 0:
            break
    return P, kept

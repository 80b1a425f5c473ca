"""Initial guesses of the collocation NLP: paths to start from (straight line, folds, another
planner's path) and their timing by the minimum-jerk law of :mod:`dynamics.timing`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dynamics.paths import JointPath
from dynamics.timing import minimum_jerk_samples
from planners.optimisation.options import fold_joint

if TYPE_CHECKING:
    from planners.problem import Problem


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative joint-space arc length at each waypoint, rad; (k, n) -> (k,)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def resample(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points of the polyline at arc lengths s (rad); (m,) -> (m, n)."""
    path = np.asarray(path, dtype=float)
    sl = arc_length(path)
    if sl[-1] <= 0:
        return np.repeat(path[:1], len(s), axis=0)
    return np.stack([np.interp(s, sl, path[:, j]) for j in range(path.shape[1])], axis=1)


def timed_guess(path: np.ndarray, T: float, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The polyline timed by the minimum-jerk law in arc length at K times evenly spaced on [0, T].

    The law is :func:`dynamics.timing.minimum_jerk_samples` along the polyline itself
    (``JointPath.from_waypoints(kind="linear")``, not a spline through the waypoints): the velocity
    follows the current segment and the corners' impulses are left out, a guess, not a feasible
    trajectory. Measured against the cubic spline through dijkstra's lattice waypoints (which
    overshoots between them): the same or lower optimum on every shipped scenario, and on
    thesis-lift at N = 50, 33 instead of 57 iterations (exact instead of acceptable).

    Returns:
        q, qd, qdd, each (n, K).
    """
    path = np.asarray(path, dtype=float)
    if arc_length(path)[-1] <= 0:
        q = np.repeat(path[:1], K, axis=0)
        z = np.zeros_like(q)
        return q.T, z.T, z.T.copy()
    _, q, qd, qdd, _ = minimum_jerk_samples(JointPath.from_waypoints(path, kind="linear"), T, K)
    return q.T, qd.T, qdd.T


def fold_path(problem: Problem, name: str, amplitude_rad: float, points: int = 41) -> np.ndarray:
    """The straight joint-space line with one joint bent by sign * amplitude * sin(pi s) (a fold start).

    Args:
        name: ``fold_jK+`` or ``fold_jK-`` (K = 2..n, 1-based joint).
        amplitude_rad: the bend at mid-path, rad.

    Returns:
        (points, n) waypoints inside the joint bounds.
    """
    j, sign = fold_joint(name)
    if j >= problem.n:
        raise ValueError(f"fold start {name!r} names joint {j + 1}, the arm has {problem.n}")
    s = np.linspace(0.0, 1.0, points)
    path = problem.start + s[:, None] * (problem.goal - problem.start)
    path[:, j] += sign * amplitude_rad * np.sin(np.pi * s)
    return np.clip(path, problem.q_min, problem.q_max)


def fold_names(n: int) -> list[str]:
    """Every fold start of an n-joint arm: joints 2..n, each both ways."""
    return [f"fold_j{j}{s}" for j in range(2, n + 1) for s in "+-"]


__all__ = ["arc_length", "fold_names", "fold_path", "resample", "timed_guess"]

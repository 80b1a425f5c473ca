"""Closed-form inverse kinematics of the planar n-link arm, with the redundancy chosen by the caller.

Conventions as in :mod:`dynamics.arm`: q_1 from the horizontal, q_2..q_n relative, the
absolute angle of link j is phi_j = q_1 + ... + q_j, and the tip is
sum_j L_j (cos phi_j, sin phi_j). For n >= 3 the tip position leaves n - 2 degrees of
freedom; they are fixed by giving the absolute angles phi_3..phi_n of the outer links.
Then the wrist (the end of link 2) is w = tip - sum_{j >= 3} L_j (cos phi_j, sin phi_j),
and links 1 and 2 reach it by the two-link law of cosines: cos q_2 = (|w|^2 - L_1^2 - L_2^2)
/ (2 L_1 L_2), q_2 = +-acos(.) (the elbow choice: the sign of q_2), and
q_1 = atan2(w_y, w_x) - atan2(L_2 sin q_2, L_1 + L_2 cos q_2).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def planar_ik(lengths: Sequence[float], tip_m: Sequence[float], outer_angles_rad: Sequence[float] = (),
              elbow_sign: int = 1) -> np.ndarray | None:
    """Joint angles (rad, (n,), each wrapped to [-pi, pi)) placing the tip at ``tip_m``, or None if out of reach.

    Args:
        lengths: link lengths L_1..L_n, m (n >= 2).
        tip_m: the tip position (x, y), m.
        outer_angles_rad: absolute angles phi_3..phi_n of links 3..n, rad (n - 2 values).
        elbow_sign: +1 for q_2 >= 0, -1 for q_2 <= 0.
    """
    L = np.asarray(lengths, dtype=float).reshape(-1)
    n = L.size
    outer = np.asarray(outer_angles_rad, dtype=float).reshape(-1)
    if n < 2:
        raise ValueError(f"planar_ik needs at least 2 links, got {n}")
    if outer.size != n - 2:
        raise ValueError(f"need {n - 2} outer link angles (links 3..{n}), got {outer.size}")
    if elbow_sign not in (1, -1):
        raise ValueError(f"elbow_sign must be +1 or -1, got {elbow_sign!r}")
    w = np.asarray(tip_m, dtype=float).reshape(2).copy()
    for j, phi in enumerate(outer):
        w -= L[j + 2] * np.array([np.cos(phi), np.sin(phi)])
    c2 = (w @ w - L[0] ** 2 - L[1] ** 2) / (2 * L[0] * L[1])
    if not -1.0 <= c2 <= 1.0:
        return None
    q2 = elbow_sign * float(np.arccos(c2))
    q1 = float(np.arctan2(w[1], w[0]) - np.arctan2(L[1] * np.sin(q2), L[0] + L[1] * np.cos(q2)))
    phi = np.concatenate([[q1, q1 + q2], outer])
    q = np.diff(phi, prepend=0.0)
    return (q + np.pi) % (2 * np.pi) - np.pi

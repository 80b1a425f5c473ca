"""Obstacle constraints of the collocation NLP: separating lines between links and convex obstacles.

Every link segment a-b at every check column is kept apart from every circle and box by a
separating line n . x = c with its own variables (n, c): ||n||^2 <= 1, n . a - c >= r_link +
margin, n . b - c >= r_link + margin, and the obstacle on the other side (n . center + r <= c for
a circle, n . v <= c for the four corners of a box). For convex shapes a separating line with
margin exists exactly when the distance is at least that margin, so the constraint is exact,
smooth (bilinear) and needs no min/clip. The floor is linear in the joint positions: every joint
and the tip stays above floor + r_link + margin.

The obstacles' geometry (centres, corners) enters the NLP as parameters and the clearances as
constraint bounds, so one NLP serves every layout with the same kinds of obstacles in the same
order (see :mod:`planners.optimisation.transcription`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from planners.optimisation.nlp import obstacle_kinds
from planners.problem.obstacles import Box, Circle

if TYPE_CHECKING:
    from planners.optimisation.nlp import Builder, CallData, Layout


def obstacle_parameters(problem: Any) -> list[np.ndarray]:
    """The numeric parameters of every circle (centre, m) and box (min corner, max corner, m), in order."""
    out = []
    for ob in problem.obstacles:
        if isinstance(ob, Circle):
            out.append(np.asarray(ob.center_m, dtype=float).reshape(2))
        elif isinstance(ob, Box):
            out.append(np.concatenate([np.asarray(ob.min_m, dtype=float), np.asarray(ob.max_m, dtype=float)]))
    return out


def numeric_verts(ob: Any) -> tuple[np.ndarray, float]:
    """Vertices (k, 2) and radius (m) of a circle (its centre) or a box (its four corners)."""
    if isinstance(ob, Circle):
        return np.asarray(ob.center_m, dtype=float).reshape(1, 2), float(ob.radius_m)
    lo, hi = np.asarray(ob.min_m, dtype=float), np.asarray(ob.max_m, dtype=float)
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]), 0.0


def declare_separating(b: Builder, kinds: tuple[str, ...], n: int, cols: int, elastic: bool) -> list[tuple]:
    """Variables of one separating line (n_x, n_y, c) per circle/box, link and check column (unbounded:
    ||n||^2 <= 1 bounds n, and redundant bounds at +-1 would be active), and the elastic slacks.

    Returns (obstacle index, link index, block name) triples.
    """
    specs = []
    for k, kind in enumerate(kinds):
        if kind == "floor":
            continue
        for i in range(n):
            name = f"sep_o{k}_l{i}"
            b.var(name, 3, cols, lambda d: (-np.inf, np.inf))
            if elastic:
                b.var(f"slack_o{k}_l{i}", 1, cols, lambda d: (0.0, np.inf))
            specs.append((k, i, name))
    return specs


def add_obstacle_constraints(b: Builder, P: Any, kinds: tuple[str, ...], n: int, specs: list[tuple],
                             elastic: bool, col_times: Any) -> Any:
    """Floor and separating-line constraints at every column of the forward kinematics P.

    Args:
        P: (2(n+1), K) joint positions, rows x_0..x_n, y_0..y_n (CasADi).
        col_times: ``fn(d)`` giving the columns' times (or path fractions) for messages.

    Returns:
        the elastic penalty (weight parameter times the sum of slacks, m; 0 without elastic mode).
    """
    import casadi as ca

    penalty = ca.MX(0)
    for k, kind in enumerate(kinds):
        if kind == "floor":
            b.con(P[n + 2:2 * n + 2, :], lambda d, k=k: (d.problem.obstacles[k].height_m + d.arm_r, np.inf),
                  name=f"clearance to the floor (obstacle {k + 1})", unit="m", row_label="joint",
                  col_times=col_times)
    ob_par = {}
    for k, kind in enumerate(kinds):
        if kind == "circle":
            c = b.param(f"ob{k}", 2)
            ob_par[k] = [(c[0], c[1])]
        elif kind == "box":
            v = b.param(f"ob{k}", 4)
            ob_par[k] = [(v[0], v[1]), (v[2], v[1]), (v[2], v[3]), (v[0], v[3])]
    for k, i, name in specs:
        S = b.get(name)
        nx_, ny_, c_ = S[0, :], S[1, :], S[2, :]
        ax, ay = P[i, :], P[n + 1 + i, :]
        bx, by = P[i + 1, :], P[n + 2 + i, :]
        # elastic mode: both sides may give way by a penalised slack sigma >= 0, so the constraints can
        # always be met and their multipliers stay below the weight; an infeasible start (a straight
        # line through a box) otherwise drove the multipliers, and Ipopt's Hessian regularisation, to
        # 1e15 in the static mode. sigma = 0 at a valid answer (checked after the solve).
        sig = b.get(f"slack_o{k}_l{i}") if elastic else 0.0
        if elastic:
            penalty = penalty + b.param("elastic_weight", 1) * ca.sum2(sig)
        b.con(nx_ * nx_ + ny_ * ny_, lambda d: (-np.inf, 1.0))
        b.con(ca.vertcat(nx_ * ax + ny_ * ay - c_ + sig, nx_ * bx + ny_ * by - c_ + sig),
              lambda d: (d.arm_r, np.inf),
              name=f"clearance of link {i + 1} to obstacle {k + 1} ({kinds[k]})", unit="m", row_label="link end",
              col_times=col_times)
        b.con(ca.vertcat(*[c_ - nx_ * vx - ny_ * vy + sig for vx, vy in ob_par[k]]),
              lambda d, k=k: (numeric_verts(d.problem.obstacles[k])[1], np.inf))
    return penalty


def separating_guess(a: np.ndarray, b: np.ndarray, ob: Any, arm_r: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial separating lines (normal (K, 2) with norm 0.9, offset (K,)) for segments a-b (K, 2)."""
    verts, rad = numeric_verts(ob)
    if isinstance(ob, Circle):
        c = verts[0]
        ab = b - a
        denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
        t = np.clip(np.sum((c - a) * ab, axis=-1) / denom, 0.0, 1.0)
        d = a + t[:, None] * ab - c
    else:
        lo, hi = verts[0], verts[2]
        s = np.linspace(0.0, 1.0, 21)
        pts = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]  # (K, 21, 2)
        cl = np.clip(pts, lo, hi)
        dist = np.linalg.norm(pts - cl, axis=-1)
        j = np.argmin(dist, axis=1)
        idx = np.arange(len(a))
        d = pts[idx, j] - cl[idx, j]
        inside = dist[idx, j] < 1e-9
        d[inside] = ((a + b) / 2 - (lo + hi) / 2)[inside]
    norm = np.linalg.norm(d, axis=-1)
    fallback = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], axis=-1)
    d = np.where((norm < 1e-12)[:, None], fallback, d)
    # start inside ||n|| <= 1, not on it: an interior-point method must not begin on a constraint
    nrm = 0.9 * d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-18)
    arm_side = np.minimum(np.sum(nrm * a, axis=-1), np.sum(nrm * b, axis=-1)) - 0.9 * arm_r
    ob_side = np.max(nrm @ verts.T, axis=-1) + 0.9 * rad
    return nrm, (arm_side + ob_side) / 2


def separating_x0(b: Layout, d: CallData, specs: list[tuple], cols: np.ndarray, elastic: bool,
                  x0: np.ndarray) -> None:
    """Fill the separating lines' (and slacks') initial values in x0 from the configurations ``cols`` (K, n)."""
    if not specs:
        return
    pts = d.problem.arm.joint_positions(cols)  # (K, n+1, 2)
    for k, i, name in specs:
        ob = d.problem.obstacles[k]
        a, e = pts[:, i, :], pts[:, i + 1, :]
        nrm, c0 = separating_guess(a, e, ob, d.arm_r)
        b.set_x0(x0, name, np.vstack([nrm.T, c0[None, :]]))
        if elastic:
            half_gap = np.minimum(np.sum(nrm * a, axis=-1), np.sum(nrm * e, axis=-1)) - c0 - 0.9 * d.arm_r
            b.set_x0(x0, f"slack_o{k}_l{i}", np.maximum(-half_gap, 0.0)[None, :] + 1e-3)


__all__ = ["add_obstacle_constraints", "declare_separating", "numeric_verts", "obstacle_kinds",
           "obstacle_parameters", "separating_guess", "separating_x0"]

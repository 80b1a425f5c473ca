"""The compiled descent of ``fast_marching``: steepest descent of the interpolated value function u.

u is the flat (C-order) value array of the joint grid q_lo + k h, inf where masked or
unreached. Everything the descent needs is computed where it goes, not over the grid:

* u at q: multilinear interpolation over the finite corners of q's cell (each corner weighs
  w + 1e-12, so that on a face or a node the other corners count when those are masked);
* grad u at a node: finite differences over finite neighbours, central, one-sided next to
  an inf, 0 on an axis where both neighbours are inf; at q: the same interpolation of the
  corner gradients over the corners where u is finite.

These are the formulas the planner used before as full-grid arrays (numpy), so the path is
the same up to the order of floating-point sums. A *touched* node is a corner or a corner's
axis neighbour read by the descent; the kernel counts the touched nodes that are valid but
have u = inf: with scikit-fmm's narrow band such a node may be one the band cut off, and the
caller then recomputes u without the band (see :func:`planners.grid.fast_marching.value_function`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# outcome codes of descend_kernel
REACHED = 0
NO_GRADIENT = 1
NOT_REACHED = 2


@njit(cache=True, nogil=True, _nrt=False)
def _cell(q, q_lo, h, shape, k0, t):  # pragma: no cover - compiled
    n = q.shape[0]
    for a in range(n):
        x = (q[a] - q_lo[a]) / h
        hi = max(shape[a] - 2, 0)
        k = math.floor(x)
        k = min(max(k, 0), hi)
        k0[a] = k
        t[a] = min(max(x - k, 0.0), 1.0)


@njit(cache=True, nogil=True, _nrt=False)
def _corner(c, k0, t, shape, strides, n, kc):  # pragma: no cover - compiled
    """Flat index and weight of corner c (bit a of c, most significant first, is axis a's offset); its
    coordinates into kc (n,)."""
    idx = 0
    w = 1.0
    for a in range(n):
        b = (c >> (n - 1 - a)) & 1
        k = min(k0[a] + b, shape[a] - 1)
        kc[a] = k
        idx += k * strides[a]
        w *= t[a] if b == 1 else 1.0 - t[a]
    return idx, w


@njit(cache=True, nogil=True, _nrt=False)
def interp_value(u, valid, shape, strides, q_lo, h, q, k0, t, kc, hits):  # pragma: no cover - compiled
    """u at q (inf if no corner is finite); hits[0] += touched valid nodes with u = inf."""
    n = q.shape[0]
    _cell(q, q_lo, h, shape, k0, t)
    num = 0.0
    den = 0.0
    for c in range(1 << n):
        idx, w = _corner(c, k0, t, shape, strides, n, kc)
        v = u[idx]
        if math.isfinite(v):
            num += (w + 1e-12) * v
            den += w + 1e-12
        elif valid[idx]:
            hits[0] += 1
    if den == 0.0:
        return np.inf
    return num / den


@njit(cache=True, nogil=True, _nrt=False)
def _node_gradient(u, valid, shape, strides, h, idx, kc, g, hits):  # pragma: no cover - compiled
    """Finite-difference gradient g (n,) of u at node idx, of coordinates kc (see the module docstring)."""
    n = shape.shape[0]
    u0 = u[idx]
    for a in range(n):
        k = kc[a]
        up = np.nan
        dn = np.nan
        if k + 1 < shape[a]:
            v = u[idx + strides[a]]
            if math.isfinite(v):
                up = (v - u0) / h
            elif valid[idx + strides[a]]:
                hits[0] += 1
        if k > 0:
            v = u[idx - strides[a]]
            if math.isfinite(v):
                dn = (u0 - v) / h
            elif valid[idx - strides[a]]:
                hits[0] += 1
        if math.isnan(up):
            g[a] = 0.0 if math.isnan(dn) else dn
        elif math.isnan(dn):
            g[a] = up
        else:
            g[a] = 0.5 * (up + dn)


@njit(cache=True, nogil=True, _nrt=False)
def interp_direction(u, valid, shape, strides, q_lo, h, q, k0, t, kc, g, acc, out, hits):  # pragma: no cover
    """The unit descent direction -grad u / |grad u| at q into ``out``; False where undefined."""
    n = q.shape[0]
    _cell(q, q_lo, h, shape, k0, t)
    for a in range(n):
        acc[a] = 0.0
    den = 0.0
    for c in range(1 << n):
        idx, w = _corner(c, k0, t, shape, strides, n, kc)
        if not math.isfinite(u[idx]):
            if valid[idx]:
                hits[0] += 1
            continue
        _node_gradient(u, valid, shape, strides, h, idx, kc, g, hits)
        for a in range(n):
            acc[a] += (w + 1e-12) * g[a]
        den += w + 1e-12
    if den == 0.0:
        return False
    nrm = 0.0
    for a in range(n):
        acc[a] /= den
        nrm += acc[a] * acc[a]
    nrm = math.sqrt(nrm)
    if not (nrm > 0.0) or not math.isfinite(nrm):
        return False
    for a in range(n):
        out[a] = -acc[a] / nrm
    return True


@njit(cache=True, nogil=True)
def descend_kernel(u, valid, shape, q_lo, h, start, goal, lo, hi, step, max_steps, pts, hits):  # pragma: no cover
    """RK2 steps of length ``step`` down u from ``start`` (see :func:`planners.grid.fast_marching.descend`).

    Writes the points into ``pts`` ((max_steps + 2, n)) and returns (outcome, number of
    points); on REACHED the last point is the goal. hits[0]: touched valid nodes with u = inf.
    """
    n = start.shape[0]
    strides = np.empty(n, np.int64)
    s = 1
    for a in range(n - 1, -1, -1):
        strides[a] = s
        s *= shape[a]
    k0 = np.empty(n, np.int64)
    kc = np.empty(n, np.int64)
    t = np.empty(n)
    g = np.empty(n)
    acc = np.empty(n)
    d1 = np.empty(n)
    d2 = np.empty(n)
    mid = np.empty(n)
    qn = np.empty(n)
    q = start.copy()
    for a in range(n):
        pts[0, a] = q[a]
    m = 1
    u_cur = interp_value(u, valid, shape, strides, q_lo, h, q, k0, t, kc, hits)
    for _it in range(max_steps):
        dist = 0.0
        for a in range(n):
            dist += (q[a] - goal[a]) ** 2
        dist = math.sqrt(dist)
        if dist <= 1.5 * h:
            break
        if not interp_direction(u, valid, shape, strides, q_lo, h, q, k0, t, kc, g, acc, d1, hits):
            return NO_GRADIENT, m
        near = dist <= 4.0 * h
        s_ = step
        moved = False
        u_new = np.inf
        for _ in range(5):
            for a in range(n):
                mid[a] = min(max(q[a] + 0.5 * s_ * d1[a], lo[a]), hi[a])
            ok2 = interp_direction(u, valid, shape, strides, q_lo, h, mid, k0, t, kc, g, acc, d2, hits)
            for a in range(n):
                qn[a] = min(max(q[a] + s_ * (d2[a] if ok2 else d1[a]), lo[a]), hi[a])
            u_new = interp_value(u, valid, shape, strides, q_lo, h, qn, k0, t, kc, hits)
            if math.isfinite(u_new) and (not near or u_new < u_cur):
                moved = True
                break
            # near the source u must decrease; anywhere, a step into a cell with no finite corner
            # (into an obstacle) would leave no gradient: halve the step
            s_ *= 0.5
        if not moved:
            if near:
                break  # stalled in the source's neighbourhood, where u is least accurate: join straight
            return NO_GRADIENT, m
        for a in range(n):
            q[a] = qn[a]
            pts[m, a] = q[a]
        m += 1
        u_cur = u_new
    else:
        return NOT_REACHED, m
    for a in range(n):
        pts[m, a] = goal[a]
    return REACHED, m + 1


def warmup() -> None:
    """Compile (or load from numba's cache) the descent on a tiny grid, for n = 2 and 3 alike."""
    for n in (2, 3):
        shape = np.full(n, 4, dtype=np.int64)
        k = np.indices(tuple(shape)).reshape(n, -1).T.astype(float)
        u = np.sqrt(((k - 1.0) ** 2).sum(axis=1))
        valid = np.ones(u.size, np.bool_)
        pts = np.empty((40, n))
        hits = np.zeros(1, np.int64)
        descend_kernel(u, valid, shape, np.zeros(n), 1.0, np.full(n, 3.0), np.ones(n), np.zeros(n),
                       np.full(n, 3.0), 0.5, 38, pts, hits)

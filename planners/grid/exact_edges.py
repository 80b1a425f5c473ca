"""The exact closed-form static cost of lattice edges, factorised per node for the search kernel.

:mod:`planners.problem.static_cost` integrates c along a straight segment in closed form:
cost = L (length_weight + 0.5 sum_{j <= m} P_jm [M(a_j - a_m, b_j - b_m) + M(a_j + a_m, b_j + b_m)]),
with a_j the absolute angle phi_j at the segment's start, b_j its change over the segment and
M(a, b) = integral_0^1 cos(a + b s) ds = cos(a + b/2) sinc(b/2). This module writes the same
sum with M(a, b) = cos(a) [cos(b/2) sinc(b/2)] - sin(a) [sin(b/2) sinc(b/2)]: the brackets depend
only on the edge's direction (b = the step's change of phi, identical for every node), and
cos a, sin a only on the node. So the kernel reads the node's n^2 angle pairs' cosines and
sines once per expansion and every edge out of it is a dot product of length 2 n^2, with no
per-edge memory (98 directions on millions of nodes would not fit). At a node, phi_j +- phi_m is
a constant of the pair plus a whole multiple of h, so the cosines and sines come from one table
per pair (a few hundred entries) instead of 2 n^2 calls of cos and sin: :func:`node_edge_costs`
on the 98-direction stencil went from 970 to 700 ns per node (thesis-lift, 5 deg), the
dijkstra extended search at 3 deg 15 % faster. The diagonal minus terms
(a = 0, b = 0, M = 1) are a constant per direction. :func:`node_edge_costs` computes the dot
products of all D directions at once with the direction innermost (the coefficients stored
(K, D)), so the compiler runs D lanes side by side instead of one chain of 2K dependent adds per
edge; every lane does the same operations in the same order as :func:`edge_cost`, so the two
agree bit for bit (tested). Tested against
:meth:`Problem.segment_static_cost_exact` (the one implementation) edge by edge.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planners.problem.static_cost import pair_weights


def exact_edge_model(problem, shape: tuple[int, ...], q_lo: np.ndarray, resolution_rad: float,
                     steps: np.ndarray) -> tuple:
    """The tuple the search kernel reads to cost edges exactly (see :func:`node_features`, :func:`edge_cost`).

    (shape (n,) int64, q_lo (n,), h, pj (K,) int64, pm (K,), sgn (K,) float64 +1/-1,
    alpha (D, K), beta (D, K), const (D,), length (D,), length_weight, feature buffer (2K,),
    alpha.T (K, D), beta.T (K, D), cost buffer (D,), angle-pair table (K, width, 2) of cos and sin,
    its first index lo (K,) int64, coordinate-sum buffer (n,) int64). The buffers are scratch space: a
    thread searching concurrently needs its own (:func:`thread_copy`).
    """
    n = len(shape)
    P = pair_weights(problem.arm.gravity_coefficients(), problem.torque_weight)
    pj, pm, sg, w = [], [], [], []
    const = 0.0
    for j in range(n):
        for m in range(j, n):
            pj.append(j)
            pm.append(m)
            sg.append(1.0)
            w.append(P[j, m])
            if m > j:
                pj.append(j)
                pm.append(m)
                sg.append(-1.0)
                w.append(P[j, m])
            else:
                const += P[j, m]  # M(0, 0) = 1
    pj_a, pm_a, sg_a, w_a = (np.array(pj, np.int64), np.array(pm, np.int64), np.array(sg), np.array(w))
    dq = np.asarray(steps, float) * float(resolution_rad)
    dphi = np.cumsum(dq, axis=1)  # (D, n)
    b = dphi[:, pj_a] + sg_a * dphi[:, pm_a]  # (D, K)
    half = 0.5 * b
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc = np.where(np.abs(half) > 1e-8, np.sin(half) / np.where(half == 0, 1.0, half), 1.0 - half * half / 6.0)
    alpha = w_a * np.cos(half) * sinc
    beta = -w_a * np.sin(half) * sinc
    length = np.linalg.norm(dq, axis=1)
    # the node's angle pairs from tables: phi_j = Q_j + h S_j with Q_j = sum_{a <= j} q_lo_a and S_j the
    # sum of the node's first j + 1 coordinates (a whole number), so phi_j +- phi_m takes one of a few
    # hundred values per pair k, tabulated once: cos and sin at (Q_j +- Q_m) + h (i + lo_k)
    shape_a = np.asarray(shape, np.int64)
    Q = np.cumsum(np.asarray(q_lo, float))
    smax = np.cumsum(shape_a - 1)  # the largest S_j
    lo = np.where(sg_a > 0, 0, -smax[pm_a])
    hi = smax[pj_a] + np.where(sg_a > 0, smax[pm_a], 0)
    width = int((hi - lo).max()) + 1
    tab = np.zeros((len(pj_a), width, 2))
    h = float(resolution_rad)
    for k in range(len(pj_a)):
        ang = (Q[pj_a[k]] + sg_a[k] * Q[pm_a[k]]) + h * np.arange(lo[k], lo[k] + width, dtype=float)
        tab[k, :, 0] = np.cos(ang)
        tab[k, :, 1] = np.sin(ang)
    return (shape_a, np.asarray(q_lo, float).copy(), h, pj_a, pm_a, sg_a,
            np.ascontiguousarray(alpha), np.ascontiguousarray(beta), np.full(len(steps), const), length,
            float(problem.length_weight), np.zeros(2 * len(pj_a)), np.ascontiguousarray(alpha.T),
            np.ascontiguousarray(beta.T), np.zeros(len(steps)), tab, lo.astype(np.int64), np.zeros(n, np.int64))


_SCRATCH = (11, 14, 17)  # the model's entries a search writes: the feature, cost and coordinate-sum buffers


def thread_copy(ex: tuple | None) -> tuple | None:
    """The model with scratch buffers of its own (for a search running on another thread)."""
    return None if ex is None else tuple(np.zeros_like(x) if i in _SCRATCH else x for i, x in enumerate(ex))


@njit(cache=True, inline="always")
def node_features(v, ex):  # pragma: no cover - compiled
    """Fill the model's buffer with cos and sin of the angle pairs phi_j +- phi_m at node v (from the tables)."""
    _features(v, ex[0], ex[3], ex[4], ex[5], ex[15], ex[16], ex[17], ex[11])


@njit(cache=True, inline="always")
def _features(v, shape, pj, pm, sg, tab, lo, S, buf):  # pragma: no cover - compiled
    """:func:`node_features` with the model's arrays as arguments."""
    n = shape.shape[0]
    r = v
    for a in range(n - 1, -1, -1):
        S[a] = r % shape[a]
        r //= shape[a]
    for a in range(1, n):
        S[a] += S[a - 1]
    K = pj.shape[0]
    for k in range(K):
        i = (S[pj[k]] + S[pm[k]] if sg[k] > 0 else S[pj[k]] - S[pm[k]]) - lo[k]
        buf[k] = tab[k, i, 0]
        buf[K + k] = tab[k, i, 1]


@njit(cache=True, inline="always")
def edge_cost(ex, d):  # pragma: no cover - compiled
    """Exact static cost of the edge in direction d from the node last given to :func:`node_features`."""
    alpha, beta, const, length, lw, buf = ex[6], ex[7], ex[8], ex[9], ex[10], ex[11]
    K = alpha.shape[1]
    s = const[d]
    for k in range(K):
        s += alpha[d, k] * buf[k] + beta[d, k] * buf[K + k]
    c = length[d] * (lw + 0.5 * s)
    return c if c > 0.0 else 0.0


@njit(cache=True)
def cost_arrays(ex):  # pragma: no cover - compiled
    """The arrays :func:`costs_from` takes, out of the model tuple: a kernel takes them out once, not per
    node (each array taken out of a tuple in compiled code costs a reference-count pair: the 98
    directions' costs of a node 350 ns from the tuple, 240 ns from arguments)."""
    return ex[0], ex[3], ex[4], ex[5], ex[15], ex[16], ex[17], ex[11], ex[8], ex[9], ex[10], ex[12], ex[13], ex[14]


@njit(cache=True, inline="always")
def node_edge_costs(v, ex):  # pragma: no cover - compiled
    """The costs of the edges of every direction out of node v (into the model's cost buffer,
    ``ex[14]``, which it returns); each equals :func:`edge_cost` bit for bit."""
    x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12, x13 = cost_arrays(ex)
    return costs_from(v, x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12, x13)


@njit(cache=True, inline="always")
def costs_from(v, shape, pj, pm, sg, tab, lo, S, buf, const, length, lw, at, bt, out):  # pragma: no cover
    """:func:`node_edge_costs` with the model's arrays as arguments (:func:`cost_arrays`)."""
    _features(v, shape, pj, pm, sg, tab, lo, S, buf)
    K = at.shape[0]
    D = out.shape[0]
    for d in range(D):
        out[d] = const[d]
    for k in range(K):
        ck = buf[k]
        sk = buf[K + k]
        for d in range(D):
            out[d] += at[k, d] * ck + bt[k, d] * sk
    for d in range(D):
        c = length[d] * (lw + 0.5 * out[d])
        out[d] = c if c > 0.0 else 0.0
    return out


@njit(cache=True)
def edge_costs_of(ex, vs, ds):  # pragma: no cover - compiled
    """Costs of the edges (vs[i], ds[i]) by the kernel's own formula (for tests and tables)."""
    out = np.empty(vs.shape[0])
    for i in range(vs.shape[0]):
        node_features(vs[i], ex)
        out[i] = edge_cost(ex, ds[i])
    return out


@njit(cache=True)
def node_edge_costs_of(ex, v):  # pragma: no cover - compiled
    """A copy of :func:`node_edge_costs` of node v (for tests)."""
    return node_edge_costs(v, ex).copy()

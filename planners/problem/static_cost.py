"""The exact static cost of a straight joint-space segment, in closed form, compiled once.

The static torques are tau_i = sum_{j >= i} k_j cos(phi_j) (:meth:`PlanarArm.static_torques`),
and along a straight segment every absolute angle phi_j is linear in the segment parameter,
so the integral of ||W tau||^2 + length_weight over the segment's arc length is a finite sum
of integrals of cos(a + b s) over [0, 1] (DESIGN.md, "a closed form worth using"): exact,
O(n^2) per segment, no sampling. This module is the one implementation: it serves
:meth:`Problem.segment_static_cost_exact` (batched) and the OMPL motion cost (scalar, called
from C++ hundreds of times per iteration). Tested against scipy quadrature.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def pair_weights(k: np.ndarray, torque_weight: np.ndarray) -> np.ndarray:
    """P (n, n), upper triangle: ||W tau||^2 = sum_{j <= m} P_jm cos(phi_j) cos(phi_m).

    P_jm = k_j k_m sum_{i <= min(j, m)} w_i^2, doubled off the diagonal; k in N·m
    (:meth:`PlanarArm.gravity_coefficients`), w the per-joint torque weights.
    """
    k = np.asarray(k, dtype=float)
    cw = np.cumsum(np.asarray(torque_weight, dtype=float) ** 2)
    n = len(k)
    P = np.zeros((n, n))
    for j in range(n):
        for m in range(j, n):
            P[j, m] = k[j] * k[m] * cw[j] * (1.0 if j == m else 2.0)
    return P


@numba.njit(cache=True, inline="always")
def cost_rate_row(TAU, r, wt, lw):  # pragma: no cover - compiled
    """c = sum_j (w_j tau_j)^2 + length_weight of row r of static torques TAU (m, n), (N·m)^2."""
    s = 0.0
    for j in range(TAU.shape[1]):
        x = TAU[r, j] * wt[j]
        s += x * x
    return s + lw


@numba.njit(cache=True, nogil=True)
def cost_rate_rows(tau, wt, lw, out):  # pragma: no cover - compiled
    """:func:`cost_rate_row` of every row of tau (m, n) into out (m,); the one formula of the static cost rate."""
    for r in range(tau.shape[0]):
        out[r] = cost_rate_row(tau, r, wt, lw)
    return out


@numba.njit(cache=True)
def mean_cos(a: float, b: float) -> float:  # pragma: no cover - compiled
    """integral_0^1 cos(a + b s) ds = cos(a + b/2) sinc(b/2), stable at b = 0."""
    h = 0.5 * b
    if abs(h) > 1e-8:
        return math.cos(a + h) * (math.sin(h) / h)
    return math.cos(a + h) * (1.0 - h * h / 6.0)


def segment_cost_py(pair_weights: np.ndarray, length_weight: float, q) -> float:
    """Exact static cost of the segment q[:n] -> q[n:] ((2n,) tuple or array), (N·m)^2·rad.

    ``pair_weights`` from :func:`pair_weights`; length_weight in (N·m)^2.
    """
    n = len(q) // 2
    length2 = 0.0
    for j in range(n):
        d = q[n + j] - q[j]
        length2 += d * d
    total = 0.0
    a_j = 0.0  # phi_j at the start of the segment
    e_j = 0.0  # phi_j at its end
    for j in range(n):
        a_j += q[j]
        e_j += q[n + j]
        a_m = a_j
        e_m = e_j
        for m in range(j, n):
            if m > j:
                a_m += q[m]
                e_m += q[n + m]
            # cos x cos y = (cos(x - y) + cos(x + y)) / 2
            total += pair_weights[j, m] * (
                mean_cos(a_j - a_m, (e_j - e_m) - (a_j - a_m)) + mean_cos(a_j + a_m, (e_j + e_m) - (a_j + a_m))
            )
    return (0.5 * total + length_weight) * math.sqrt(length2)


segment_cost = numba.njit(cache=True)(segment_cost_py)
# the same, compiled without reference counting, for compiled callers (the relaxation calls it per trial;
# numba counts references to its array arguments at each call otherwise, see planners.problem.motion,
# "one configuration"). Not for Python's calls: from Python (OMPL's motion cost) it is slower, 530-600
# against 330-480 ns a call.
segment_cost_nocount = numba.njit(cache=True, _nrt=False)(segment_cost_py)


@numba.njit(cache=True)
def segment_costs(pair_weights: np.ndarray, length_weight: float, qq: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Batched :func:`segment_cost`: qq (m, 2n) rows [qa, qb] -> (m,) costs."""
    out = np.empty(qq.shape[0])
    for r in range(qq.shape[0]):
        out[r] = segment_cost_nocount(pair_weights, length_weight, qq[r])
    return out

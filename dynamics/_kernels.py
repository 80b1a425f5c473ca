"""Compiled inner loops of the arm model (numba), for the batch sizes of lattices (10^6 and more)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=True)
def static_torques_kernel(q: np.ndarray, k: np.ndarray, out: np.ndarray) -> np.ndarray:  # pragma: no cover
    """tau_i = sum_{j >= i} k_j cos(q_1 + ... + q_j) for each row of q (m, n); writes out (m, n)."""
    m, n = q.shape
    for r in range(m):
        phi = 0.0
        for j in range(n):
            phi += q[r, j]
            out[r, j] = k[j] * np.cos(phi)
        acc = 0.0
        for j in range(n - 1, -1, -1):
            acc += out[r, j]
            out[r, j] = acc
    return out


@numba.njit(cache=True)
def joint_positions_kernel(q: np.ndarray, lengths: np.ndarray, out: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Base, joints and tip of each row of q (m, n): writes out (m, n+1, 2), m; x = sum L_j cos(phi_j), y with sin."""
    m, n = q.shape
    for r in range(m):
        phi = 0.0
        x = 0.0
        y = 0.0
        out[r, 0, 0] = 0.0
        out[r, 0, 1] = 0.0
        for j in range(n):
            phi += q[r, j]
            x += lengths[j] * np.cos(phi)
            y += lengths[j] * np.sin(phi)
            out[r, j + 1, 0] = x
            out[r, j + 1, 1] = y
    return out

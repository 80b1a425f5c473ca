"""The weightlifting arm: an n-link planar arm in a vertical plane.

Model (thesis sec. 2.1, with the corrections of ERRATA.md): DH table alpha_i = 0,
a_i = L_i, d_i = 0; uniform links of mass m_i with the COM at L_i/2 and inertia
m_i L_i^2 / 12 about it; a payload M as a point mass at the tip; gravity g along -y.
q_1 is measured from the horizontal and q_2..q_n are relative, counter-clockwise
positive, so the arm hangs straight down at q = (-pi/2, 0, ..., 0).

The recursive Newton-Euler algorithm is written once, in :func:`rnea`, over plain
arithmetic and a ``sin``/``cos`` namespace, so the same code runs batched on numpy
arrays of any leading shape and on CasADi SX/MX symbols (see :mod:`dynamics.symbolic`).
Frames follow ERRATA sec. 2: frame i has the orientation of DH frame i (x_i along
link i) and its origin at joint i; planar vectors are kept as (x, y) component pairs
and angular quantities as their z component.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from dynamics._kernels import joint_positions_kernel, static_torques_kernel


def rnea(
    lengths: Sequence[float],
    masses: Sequence[float],
    payload: float,
    gravity: float,
    q: Sequence[Any],
    qd: Sequence[Any] | None,
    qdd: Sequence[Any] | None,
    xp: ModuleType = np,
) -> list[Any]:
    """Recursive Newton-Euler inverse dynamics of the planar arm.

    Args:
        lengths, masses: per link, m and kg.
        payload: point mass at the tip, kg.
        gravity: m/s^2 (acts along -y; enters as the base accelerating up, ERRATA (2-19)).
        q, qd, qdd: sequences of n joint quantities (rad, rad/s, rad/s^2); each item an
            array of any common batch shape or a CasADi symbol. ``None`` for qd / qdd
            means zero (and skips those terms).
        xp: namespace providing ``sin`` and ``cos`` (numpy or casadi).

    Returns:
        list of n joint torques (N·m), each of the batch shape.
    """
    n = len(lengths)
    # forward pass: absolute angular velocity / acceleration (z), and the linear
    # acceleration of each frame origin and COM, expressed in that link's frame.
    w, wd = 0.0, 0.0
    ax, ay = 0.0, gravity  # ^0vd_0 = [0, g]: gravity as an upward base acceleration
    prev_len = 0.0  # ^{i-1}r_i = [L_{i-1}, 0], ^0r_1 = 0
    Fx, Fy, N = [], [], []
    cs, sn = [], []
    for i in range(n):
        # acceleration of origin i, in frame i-1 (uses w_{i-1}, wd_{i-1}; ERRATA (2-3))
        bx = ax - w * w * prev_len
        by = ay + wd * prev_len
        c, s = xp.cos(q[i]), xp.sin(q[i])
        cs.append(c)
        sn.append(s)
        ax, ay = c * bx + s * by, -s * bx + c * by  # ^iR_{i-1}
        if qd is not None:
            w = w + qd[i]
        if qdd is not None:
            wd = wd + qdd[i]
        half = 0.5 * lengths[i]
        # COM acceleration (ERRATA (2-4)): wd x r_c + w x (w x r_c) + vd
        cx = ax - w * w * half
        cy = ay + wd * half
        Fx.append(masses[i] * cx)
        Fy.append(masses[i] * cy)
        N.append(masses[i] * lengths[i] ** 2 / 12.0 * wd)  # planar: w x I w = 0
        prev_len = lengths[i]
    # backward pass. The payload's force acts at ^nr_{n+1} = [L_n, 0] (ERRATA (2-31, 2-33)).
    Ln = lengths[n - 1]
    fx = payload * (ax - w * w * Ln)
    fy = payload * (ay + wd * Ln)
    nz = 0.0
    tau: list[Any] = [0.0] * n
    for i in range(n - 1, -1, -1):
        if i == n - 1:
            rfx, rfy = fx, fy  # payload force already in frame n
        else:
            c, s = cs[i + 1], sn[i + 1]  # ^iR_{i+1} (ERRATA (2-11): the transpose)
            rfx, rfy = c * fx - s * fy, s * fx + c * fy
        nz = N[i] + nz + 0.5 * lengths[i] * Fy[i] + lengths[i] * rfy
        fx, fy = rfx + Fx[i], rfy + Fy[i]
        tau[i] = nz
    return tau


@dataclass(frozen=True)
class PlanarArm:
    """An n-link planar arm lifting a point payload (SI units).

    Args:
        lengths: link lengths, m, shape (n,).
        masses: link masses, kg, shape (n,).
        payload: payload mass at the tip, kg.
        gravity: gravitational acceleration, m/s^2.
    """

    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    payload: float = 0.0
    gravity: float = 9.81
    _k: np.ndarray = field(init=False, repr=False, compare=False)
    _lengths: np.ndarray = field(init=False, repr=False, compare=False)

    def __init__(
        self, lengths: Sequence[float], masses: Sequence[float], payload: float = 0.0, gravity: float = 9.81
    ) -> None:
        lengths = tuple(float(x) for x in np.ravel(lengths))
        masses = tuple(float(x) for x in np.ravel(masses))
        if len(lengths) < 1:
            raise ValueError("a PlanarArm needs at least one link")
        if len(masses) != len(lengths):
            raise ValueError(f"lengths has {len(lengths)} entries but masses has {len(masses)}")
        if any(not (x > 0) for x in lengths):
            raise ValueError(f"link lengths must be positive, got {list(lengths)}")
        if any(not (x > 0) for x in masses):
            raise ValueError(f"link masses must be positive, got {list(masses)}")
        if not (payload >= 0):
            raise ValueError(f"payload must be >= 0, got {payload}")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "payload", float(payload))
        object.__setattr__(self, "gravity", float(gravity))
        object.__setattr__(self, "_k", self._gravity_coefficients())
        object.__setattr__(self, "_lengths", np.asarray(lengths, dtype=float))

    @property
    def n(self) -> int:
        """Number of links (= joints)."""
        return len(self.lengths)

    @property
    def reach(self) -> float:
        """Fully extended length, m."""
        return float(sum(self.lengths))

    def with_payload(self, payload: float) -> PlanarArm:
        return PlanarArm(self.lengths, self.masses, payload, self.gravity)

    # ----------------------------------------------------------- kinematics

    def absolute_angles(self, q: np.ndarray) -> np.ndarray:
        """phi_j = q_1 + ... + q_j, the angle of link j from the horizontal; (..., n)."""
        return np.cumsum(np.asarray(q, dtype=float), axis=-1)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Base, joints and tip in the arm's plane, m; (..., n) -> (..., n+1, 2)."""
        q = np.ascontiguousarray(q, dtype=float)
        self._check_shape(q)
        flat = q.reshape(-1, self.n)
        out = joint_positions_kernel(flat, self._lengths, np.empty((flat.shape[0], self.n + 1, 2)))
        return out.reshape(*q.shape[:-1], self.n + 1, 2)

    def tip(self, q: np.ndarray) -> np.ndarray:
        """End-effector (payload) position, m; (..., n) -> (..., 2)."""
        return self.joint_positions(q)[..., -1, :]

    # ----------------------------------------------------------- dynamics

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques by RNEA, N·m; q, qd, qdd (..., n) -> (..., n), batched."""
        q, qd, qdd = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (q, qd, qdd)))
        self._check_shape(q)
        tau = rnea(self.lengths, self.masses, self.payload, self.gravity, _cols(q), _cols(qd), _cols(qdd))
        return np.stack(np.broadcast_arrays(*tau), axis=-1)

    def static_torques(self, q: np.ndarray) -> np.ndarray:
        """Torques holding the arm and payload still (qd = qdd = 0), N·m; (..., n) -> (..., n).

        Uses the closed form tau_i = sum_{j>=i} k_j cos(phi_j) (see
        :meth:`gravity_coefficients`), which equals the RNEA at rest (tested).
        """
        q = np.ascontiguousarray(q, dtype=float)
        if q.ndim == 2 and q.shape[1] == self.n:  # a batch as it is (no reshapes: 1 us of 10 for 1000 rows)
            return static_torques_kernel(q, self._k, np.empty_like(q))
        self._check_shape(q)
        flat = q.reshape(-1, self.n)
        out = static_torques_kernel(flat, self._k, np.empty_like(flat))
        return out.reshape(q.shape)

    gravity_torques = static_torques

    def gravity_coefficients(self) -> np.ndarray:
        """k_j = g (m_j L_j / 2 + (m_{j+1} + ... + m_n + M) L_j), N·m, shape (n,).

        The static torque of joint i is sum_{j >= i} k_j cos(phi_j).
        """
        return self._k.copy()

    def _gravity_coefficients(self) -> np.ndarray:
        m = np.asarray(self.masses)
        L = np.asarray(self.lengths)
        outboard = np.concatenate([np.cumsum(m[::-1])[::-1][1:], [0.0]]) + self.payload
        return self.gravity * (m * L / 2 + outboard * L)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q), kg·m^2; (..., n) -> (..., n, n)."""
        q = np.asarray(q, dtype=float)
        self._check_shape(q)
        zero = np.zeros_like(q)
        cols = []
        for j in range(self.n):
            e = np.zeros_like(q)
            e[..., j] = 1.0
            tau = rnea(self.lengths, self.masses, self.payload, 0.0, _cols(q), None, _cols(e))
            cols.append(np.stack(np.broadcast_arrays(*tau), axis=-1))
        del zero
        return np.stack(cols, axis=-1)

    def bias_torques(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, qd) qd + G(q), N·m; (..., n) -> (..., n)."""
        return self.inverse_dynamics(q, qd, np.zeros_like(np.asarray(q, dtype=float)))

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations qdd = M^-1 (tau - C qd - G), rad/s^2; (..., n) -> (..., n)."""
        q, qd, tau = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (q, qd, tau)))
        rhs = tau - self.bias_torques(q, qd)
        return np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0]

    def _check_shape(self, q: np.ndarray) -> None:
        if q.shape[-1:] != (self.n,):
            raise ValueError(f"expected joint arrays of shape (..., {self.n}), got {q.shape}")


def _cols(a: np.ndarray) -> list[np.ndarray]:
    return [a[..., i] for i in range(a.shape[-1])]

"""The quintic Hermite interpolant of knot values (q, qd, qdd): collocation's output trajectory.

Linear in the knot values, so the same formula serves as NLP constraints (CasADi) and as the output
and its dense check (numpy): :func:`quintic_at` at a fraction of every interval, :func:`dense_quintic`
sampled uniformly, :func:`extremum_samples` where a joint's speed or acceleration peaks, and
:func:`bernstein_inner` the inner Bernstein coefficients of q, qd or qdd on every interval, whose
bounds bound the whole polynomial (the collocation NLP's limits between the knots).
"""

from __future__ import annotations

from functools import cache
from math import comb
from typing import Any

import numpy as np


def knots(X: Any, hs: bool) -> Any:
    """The knot columns of a collocation matrix (every other column for Hermite-Simpson)."""
    return X[:, ::2] if hs else X


def quintic_at(Q: Any, QD: Any, QDD: Any, s: float, h: Any, deriv: int = 0) -> Any:
    """The quintic Hermite interpolant of knot values (q, qd, qdd), each (n, N+1), at fraction s of every
    interval of length h: (n, N) values of q (deriv 0), qd (1) or qdd (2). Linear in the knot values;
    works on numpy arrays and CasADi matrices alike (h may be symbolic)."""
    basis = (
        (1 - 10 * s**3 + 15 * s**4 - 6 * s**5, -30 * s**2 + 60 * s**3 - 30 * s**4, -60 * s + 180 * s**2 - 120 * s**3),
        (s - 6 * s**3 + 8 * s**4 - 3 * s**5, 1 - 18 * s**2 + 32 * s**3 - 15 * s**4, -36 * s + 96 * s**2 - 60 * s**3),
        (0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5, s - 4.5 * s**2 + 6 * s**3 - 2.5 * s**4,
         1 - 9 * s + 18 * s**2 - 10 * s**3),
        (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3),
        (-4 * s**3 + 7 * s**4 - 3 * s**5, -12 * s**2 + 28 * s**3 - 15 * s**4, -24 * s + 84 * s**2 - 60 * s**3),
        (0.5 * s**3 - s**4 + 0.5 * s**5, 1.5 * s**2 - 4 * s**3 + 2.5 * s**4, 3 * s - 12 * s**2 + 10 * s**3),
    )
    H = [bf[deriv] for bf in basis]
    v = (H[0] * Q[:, :-1] + H[1] * h * QD[:, :-1] + H[2] * h**2 * QDD[:, :-1]
         + H[3] * Q[:, 1:] + H[4] * h * QD[:, 1:] + H[5] * h**2 * QDD[:, 1:])
    return v / h**deriv


@cache
def _bernstein_rows(deriv: int, pieces: int = 1) -> np.ndarray:
    """(6, m): column i holds the weights of the six knot values (q0, h qd0, h^2 qdd0, q1, h qd1, h^2 qdd1,
    the order of :func:`quintic_at`) in the i-th Bernstein coefficient of the deriv-th s-derivative of the
    interpolant (degree d = 5 - deriv) on the pieces [k / pieces, (k + 1) / pieces] of s in [0, 1], piece by
    piece, the two ends of the interval left out and a coefficient shared by two pieces given once:
    m = pieces d - 1. From :func:`quintic_at` itself at d + 1 points per piece, by the Bernstein
    collocation matrix, so there is one interpolant formula; the weights are rationals (e.g. speed,
    one piece: b1 = qd0 + h qdd0 / 4), recovered to rounding."""
    d = 5 - deriv
    x = np.linspace(0.0, 1.0, d + 1)
    B = np.array([[comb(d, i) * xi**i * (1 - xi) ** (d - i) for i in range(d + 1)] for xi in x])
    unit = np.eye(6)
    cols = []
    for k in range(pieces):
        s = (k + x) / pieces
        vals = np.array([[float(quintic_at(unit[j, [0, 3]][None], unit[j, [1, 4]][None], unit[j, [2, 5]][None],
                                           float(si), 1.0, deriv)[0, 0]) for si in s] for j in range(6)])
        W = np.linalg.solve(B, vals.T).T  # (6, d + 1), this piece's coefficients
        cols.append(W[:, 1:] if k < pieces - 1 else W[:, 1:-1])  # its first is the last piece's last
    W = np.hstack(cols)
    scale = float(120 * pieces**5)
    exact = np.round(W * scale) / scale  # exact zeros add no Jacobian entries
    assert np.allclose(W, exact, rtol=0.0, atol=1e-9), "Bernstein weights of the quintic Hermite are not rational"
    return exact


def bernstein_inner(Q: Any, QD: Any, QDD: Any, h: Any, deriv: int, pieces: int = 1) -> list[Any]:
    """The inner Bernstein coefficients of q (deriv 0), qd (1) or qdd (2) of the quintic Hermite through knot
    values (q, qd, qdd), each (n, N+1), on every interval of length h, split into ``pieces`` equal parts:
    pieces (5 - deriv) - 1 matrices (n, N), in order along the interval (the two end coefficients are the
    knot values themselves).

    A polynomial on an interval lies in the convex hull of its Bernstein coefficients, so bounds on these
    and on the knot values hold everywhere between the knots, not only at samples: linear, sufficient
    (not necessary) constraints; splitting the interval tightens the hull (its excess over the polynomial
    falls as 1 / pieces^2). Works on numpy arrays and CasADi matrices alike (h may be symbolic).
    """
    W = _bernstein_rows(deriv, pieces)
    terms = (Q[:, :-1], h * QD[:, :-1], h**2 * QDD[:, :-1], Q[:, 1:], h * QD[:, 1:], h**2 * QDD[:, 1:])
    out = []
    for i in range(W.shape[1]):
        v = sum(float(w) * t for w, t in zip(W[:, i], terms, strict=True) if w != 0.0)
        out.append(v / h**deriv)
    return out


def dense_quintic(tk: np.ndarray, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray,
                  S: int) -> tuple[np.ndarray, ...]:
    """Samples of the quintic Hermite through knots at times tk (m,) with values (m, n): S per interval.

    Returns t (N S + 1,), q, qd, qdd (N S + 1, n).
    """
    h = tk[1] - tk[0]
    fr = np.arange(S) / S
    parts = [np.stack([quintic_at(Q.T, QD.T, QDD.T, f, h, d).T for f in fr], axis=1).reshape(-1, Q.shape[1])
             for d in range(3)]
    t = (tk[:-1, None] + fr[None, :] * h).reshape(-1)
    q, qd, qdd = (np.vstack([p, last[-1:]]) for p, last in zip(parts, (Q, QD, QDD), strict=True))
    return np.append(t, tk[-1]), q, qd, qdd


def extremum_samples(tk: np.ndarray, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray) -> tuple[np.ndarray, ...]:
    """q, qd, qdd (m, n) of the quintic Hermite through the knots where some joint's speed or acceleration
    peaks inside an interval: the real roots in (0, 1) of its second and third derivatives in s (a cubic
    and a quadratic).

    Sampling alone misses such peaks: measured on thesis-lift at N = 20, 100 samples per interval put an
    acceleration 0.5e-4 (relative) below its true peak.
    """
    h = tk[1] - tk[0]
    s6 = np.linspace(0.0, 1.0, 6)
    vals = np.stack([quintic_at(Q.T, QD.T, QDD.T, f, h) for f in s6])  # (6, n, N)
    C = np.linalg.solve(np.vander(s6, 6, increasing=True), vals.reshape(6, -1)).reshape(vals.shape)
    k = np.arange(6.0)
    d2 = (k[2:] * (k[2:] - 1))[:, None, None] * C[2:]  # coefficients of d2q/ds2 (s^0..s^3)
    d3 = (k[3:] * (k[3:] - 1) * (k[3:] - 2))[:, None, None] * C[3:]
    where: list[tuple[int, float]] = []
    for j in range(C.shape[1]):
        for i in range(C.shape[2]):
            for poly in (d2[:, j, i], d3[:, j, i]):
                r = np.roots(poly[::-1]) if np.any(np.abs(poly[1:]) > 0) else np.zeros(0)
                where += [(i, float(x.real)) for x in r if abs(x.imag) < 1e-12 and 0.0 < x.real < 1.0]
    n = Q.shape[1]
    if not where:
        return np.zeros((0, n)), np.zeros((0, n)), np.zeros((0, n))
    idx = np.array([w[0] for w in where])
    sv = np.array([w[1] for w in where])
    P = sv[:, None] ** k[None, :]  # (m, 6)
    P1 = np.hstack([np.zeros((len(sv), 1)), k[1:] * sv[:, None] ** (k[1:] - 1)])
    P2 = np.hstack([np.zeros((len(sv), 2)), k[2:] * (k[2:] - 1) * sv[:, None] ** (k[2:] - 2)])
    Ci = C[:, :, idx]  # (6, n, m)
    q = np.einsum("mk,knm->mn", P, Ci)
    return q, np.einsum("mk,knm->mn", P1, Ci) / h, np.einsum("mk,knm->mn", P2, Ci) / h**2


def dense_torque(tau_cols: np.ndarray, hs: bool, S: int) -> np.ndarray:
    """The collocated torques (K, n) interpolated as the scheme assumes, S samples per interval."""
    fr = (np.arange(S) / S)[None, :, None]
    if hs:
        t0, tc, t1 = tau_cols[0:-2:2, None], tau_cols[1:-1:2, None], tau_cols[2::2, None]
        v = 2 * (fr - 0.5) * (fr - 1) * t0 - 4 * fr * (fr - 1) * tc + 2 * fr * (fr - 0.5) * t1
    else:
        v = tau_cols[:-1, None] + fr * (tau_cols[1:, None] - tau_cols[:-1, None])
    return np.vstack([v.reshape(-1, tau_cols.shape[1]), tau_cols[-1:]])


__all__ = ["bernstein_inner", "dense_quintic", "dense_torque", "extremum_samples", "knots", "quintic_at"]

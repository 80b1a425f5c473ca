"""Geometric joint-space paths q(u) with derivatives and arc length, for the timing laws.

A time law needs a path it can differentiate. :class:`JointPath` wraps any curve that is
callable and has ``derivative(u, k)`` (the :class:`CurveLike` protocol; a
``planners.bspline.BSplineCurve`` satisfies it, and so does anything else a planner passes),
or builds one through waypoints (:meth:`JointPath.from_waypoints`). It adds the joint-space
arc length s(u) = integral of ||q'(u)|| du and its inverse u(s), which the fixed-duration law
and the TOPP-RA grid use.

Nothing here knows about planning: ``dynamics`` does not import ``planners``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.interpolate import BPoly, make_interp_spline

__all__ = ["CurveLike", "JointPath", "as_joint_path"]

# 5-point Gauss-Legendre rule on [0, 1]
_GX, _GW = np.polynomial.legendre.leggauss(5)
_GX = (_GX + 1) / 2
_GW = _GW / 2


@runtime_checkable
class CurveLike(Protocol):
    """What a timing law needs from a path: q(u) and its u-derivatives.

    ``curve(u)`` maps (m,) parameters to (m, n) joint angles (rad) and
    ``curve.derivative(u, k)`` gives d^k q / du^k, same shape. An optional ``domain``
    attribute (u0, u1) gives the parameter interval; without one it is (0, 1).
    """

    def __call__(self, u: Any) -> np.ndarray: ...

    def derivative(self, u: Any, k: int = 1) -> np.ndarray: ...


class _ScipyCurve:
    """Adapter: a scipy BSpline / PPoly-like spline (``spl(x, nu)``) as a :class:`CurveLike`."""

    def __init__(self, spline: Any, domain: tuple[float, float], knots: Any = None) -> None:
        self.spline = spline
        self.domain = domain
        self.knots = np.asarray(getattr(spline, "t", []) if knots is None else knots, dtype=float)

    def __call__(self, u: Any) -> np.ndarray:
        return np.asarray(self.spline(u))

    def derivative(self, u: Any, k: int = 1) -> np.ndarray:
        return np.asarray(self.spline(u, nu=k))


class JointPath:
    """A joint-space path q(u), u in ``domain``, with derivatives and arc length.

    Args:
        curve: any :class:`CurveLike` object.
        domain: (u0, u1); default ``curve.domain`` if it has one, else (0, 1).
        pieces: number of sub-intervals of the arc-length table (5-point Gauss each).

    Attributes:
        domain: (u0, u1).
        dof: number of joints n.
        length: joint-space arc length, rad.
    """

    def __init__(self, curve: CurveLike, domain: tuple[float, float] | None = None, pieces: int = 512) -> None:
        if not (callable(curve) and hasattr(curve, "derivative")):
            raise TypeError("a JointPath needs a curve with __call__(u) and derivative(u, k)")
        self.curve = curve
        if domain is None:
            domain = getattr(curve, "domain", (0.0, 1.0))
        u0, u1 = (float(x) for x in domain)
        if not u1 > u0:
            raise ValueError(f"path domain must have u1 > u0, got {domain}")
        self.domain = (u0, u1)
        q0 = np.asarray(curve(np.array([u0])), dtype=float)
        self.dof = int(q0.reshape(1, -1).shape[1])
        # arc-length table s(u_i) at piece boundaries
        # pieces end at the curve's knots (if it has any) so the Gauss rule never straddles a kink
        knots = getattr(curve, "knots", None)
        ub = np.linspace(u0, u1, int(pieces) + 1)
        if knots is not None:
            kn = np.asarray(knots, dtype=float).reshape(-1)
            ub = np.union1d(ub, kn[(kn > u0) & (kn < u1)])
        self._ub = ub
        h = np.diff(self._ub)
        nodes = self._ub[:-1, None] + h[:, None] * _GX[None, :]
        speed = self.speed(nodes.reshape(-1)).reshape(nodes.shape)
        self._sb = np.concatenate([[0.0], np.cumsum((speed * _GW).sum(axis=1) * h)])
        self.length = float(self._sb[-1])

    def __repr__(self) -> str:
        return f"JointPath(dof={self.dof}, domain={self.domain}, length={self.length:.6g} rad)"

    # --------------------------------------------------------- construction

    @classmethod
    def from_waypoints(cls, waypoints: np.ndarray, kind: str = "cubic") -> JointPath:
        """A path through (k, n) waypoints, parameterised by chord length u in [0, 1].

        Args:
            waypoints: (k, n) joint angles, rad; consecutive duplicates are dropped.
            kind: "cubic" (C2 interpolating cubic spline, not-a-knot ends; natural ends when
                there are only 3 points; a straight line for 2 points) or "linear" (the
                polyline itself: C0, its second derivative is zero inside segments).
        """
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or len(w) < 1:
            raise ValueError(f"waypoints must be (k, n), got shape {w.shape}")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 0])
        w = w[keep]
        if len(w) < 2:
            raise ValueError("a path needs at least two distinct waypoints")
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        u = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
        u[-1] = 1.0
        if kind == "linear" or len(w) == 2:
            spl = make_interp_spline(u, w, k=1)
        elif kind == "cubic":
            spl = make_interp_spline(u, w, k=3, bc_type="natural" if len(w) == 3 else None)
        else:
            raise ValueError(f"unknown path kind {kind!r}; use 'cubic' or 'linear'")
        return cls(_ScipyCurve(spl, (0.0, 1.0)))

    @classmethod
    def from_trajectory(cls, times: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> JointPath:
        """The geometric path of a sampled trajectory, parameterised by its own time u = t.

        The quintic Hermite interpolant of (q, qd, qdd) at the samples (C2; scipy
        ``BPoly.from_derivatives``): a trajectory that is itself piecewise quintic with (q, qd, qdd)
        consistent at the samples, like direct collocation's output, is reproduced exactly, so the
        path's curvature is the trajectory's, not that of a spline through resampled points. At a
        rest end q'(u) = qd = 0 (the timing laws handle it: the speed there is then free).

        Args:
            times: (k,) s, strictly increasing (k >= 2).
            q, qd, qdd: (k, n) rad, rad/s, rad/s^2.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        arrs = [np.asarray(a, dtype=float) for a in (q, qd, qdd)]
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("a trajectory path needs at least two samples at strictly increasing times")
        if any(a.ndim != 2 or a.shape != arrs[0].shape or len(a) != len(t) for a in arrs):
            raise ValueError(f"q, qd, qdd must all be (k, n) with k = {len(t)}")
        spl = BPoly.from_derivatives(t, np.stack(arrs, axis=1))
        return cls(_ScipyCurve(spl, (float(t[0]), float(t[-1])), knots=t))

    # --------------------------------------------------------- evaluation

    def __call__(self, u: Any) -> np.ndarray:
        """q(u); (m,) -> (m, n), scalar -> (n,)."""
        return self._eval(u, 0)

    def derivative(self, u: Any, k: int = 1) -> np.ndarray:
        """d^k q / du^k; (m,) -> (m, n), scalar -> (n,)."""
        return self._eval(u, int(k))

    def _eval(self, u: Any, k: int) -> np.ndarray:
        u_arr = np.asarray(u, dtype=float)
        flat = np.clip(u_arr.reshape(-1), *self.domain)
        out = self.curve(flat) if k == 0 else self.curve.derivative(flat, k)
        out = np.asarray(out, dtype=float).reshape(flat.size, -1)
        return out.reshape((*u_arr.shape, out.shape[1]))

    def speed(self, u: Any) -> np.ndarray:
        """||q'(u)||, rad per unit u."""
        return np.linalg.norm(self.derivative(u, 1), axis=-1)

    # --------------------------------------------------------- arc length

    def arc_length(self, u: Any) -> np.ndarray:
        """s(u) = integral from u0 to u of ||q'||, rad (accurate to the Gauss rule, ~1e-12 relative)."""
        u_arr = np.asarray(u, dtype=float)
        flat = np.clip(u_arr.reshape(-1), *self.domain)
        i = np.clip(np.searchsorted(self._ub, flat, side="right") - 1, 0, len(self._ub) - 2)
        a = self._ub[i]
        h = flat - a
        nodes = a[:, None] + h[:, None] * _GX[None, :]
        part = (self.speed(nodes.reshape(-1)).reshape(nodes.shape) * _GW).sum(axis=1) * h
        return (self._sb[i] + part).reshape(u_arr.shape)

    def parameter_at(self, s: Any, iterations: int = 4) -> np.ndarray:
        """u(s), the inverse of :meth:`arc_length`, by table interpolation and Newton steps."""
        s_arr = np.asarray(s, dtype=float)
        flat = np.clip(s_arr.reshape(-1), 0.0, self.length)
        if self.length == 0:
            return np.full(s_arr.shape, self.domain[0])
        u = np.interp(flat, self._sb, self._ub)
        lo, hi = self.domain
        for _ in range(iterations):
            err = self.arc_length(u) - flat
            sp = np.maximum(self.speed(u), 1e-12)
            u = np.clip(u - err / sp, lo, hi)
        return u.reshape(s_arr.shape)

    def sample_by_arc_length(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(u, q) at m points evenly spaced in arc length; (m,), (m, n)."""
        s = np.linspace(0.0, self.length, int(m))
        u = self.parameter_at(s)
        u[0], u[-1] = self.domain
        return u, self(u)


def as_joint_path(path: Any) -> JointPath:
    """A :class:`JointPath` from a JointPath, any :class:`CurveLike`, or (k, n) waypoints (cubic)."""
    if isinstance(path, JointPath):
        return path
    if callable(path) and hasattr(path, "derivative"):
        return JointPath(path)
    arr = np.asarray(path, dtype=float)
    if arr.ndim == 2:
        return JointPath.from_waypoints(arr)
    raise TypeError(f"cannot make a joint path from {type(path).__name__}")

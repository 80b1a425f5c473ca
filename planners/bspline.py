"""B-spline curves and the thesis's least-squares B-spline fit (thesis sec. 2.3, eqs 2-38 .. 2-47).

A curve of order k (degree k - 1) with control points P_0 .. P_n (n + 1 of them) is

    P(u) = sum_j P_j N_{j,k}(u),    t_{k-1} <= u <= t_{n+1}                       (2-38)

with the Cox-de Boor basis

    N_{i,k}(u) = (u - t_i) N_{i,k-1}(u) / (t_{i+k-1} - t_i)
               + (t_{i+k} - u) N_{i+1,k-1}(u) / (t_{i+k} - t_{i+1})                (2-39)
    N_{i,1}(u) = 1 if t_i <= u < t_{i+1}, else 0                                   (2-40)

and the open-uniform knots

    t_i = 0 (0 <= i < k),  i - k + 1 (k <= i <= n),  n - k + 2 (n < i <= n + k)   (2-41)

so that u runs over [0, n - k + 2] and the curve starts at P_0 and ends at P_n.

Reading of the printed equations (where the seed is ambiguous or slips):

- (2-38) writes N_{i,k} inside a sum over j; it means N_{j,k}.
- (2-40) is printed closed on both sides, t_i <= u <= t_{i+1}. Taken literally, two first-order
  functions are 1 at every interior knot and the basis stops summing to one there (order 2, knots
  0,0,1,2,2: N_{1,2}(1) = 2). We use the half-open span [t_i, t_{i+1}) and close only the last
  non-empty span on the right, so that P(u_max) = P_n. With the thesis's rule "N_{i,1} = 0 where
  t_i = t_{i+1}" this is the standard convention (de Boor; scipy.interpolate.BSpline).
- In (2-39) a term whose denominator is zero is zero (0/0 := 0), as the worked example uses.
- In the worked example the printed denominators of N_{0,3} (t_3 - t_1, t_4 - t_2) and of the
  second term of N_{2,3} (t_5 - t_2) are slips for t_2 - t_0, t_3 - t_1 and t_5 - t_3; the printed
  results (1 - u)^2, 2u(1 - u), u^2 are right and are what (2-39) gives.

The fit (sec. 2.3.2): given waypoints P_1 .. P_j, find n control points B_1 .. B_n of an order-k
curve with P(u_i) ~ P_i, where the u_i are chord-length parameters scaled to [0, u_max] (2-47).
In matrix form [P] = [N][B] (2-43) with N_{ir} = N_{r,k}(u_i). When n = j the system is square
and solved exactly (2-44, interpolation); when n < j it is solved in the least-squares sense. The
thesis writes the normal equations (2-45, 2-46) with an explicit inverse of N^T N; we solve the
same least-squares problem with an orthogonal factorisation (numpy.linalg.lstsq, SVD), which
avoids squaring the condition number. The thesis's side condition is

    2 < k < n <= j                                                                 (2-42)

where n here counts the new control points (in 2-38 and 2-41, n is that count minus one): the
order is at least 3 (at least quadratic), strictly below the number of control points, and there
are no more control points than waypoints. :meth:`BSplineCurve.fit` enforces it as printed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BSplineCurve", "BSplineFit", "basis_matrix", "chord_length_parameters", "open_uniform_knots"]


def open_uniform_knots(n_control: int, order: int) -> np.ndarray:
    """Open-uniform knot vector of eq. 2-41.

    Args:
        n_control: number of control points (n + 1 in the thesis's notation of 2-38).
        order: k, the order (degree k - 1), 1 <= k <= n_control.

    Returns:
        (n_control + order,) knots t_0 .. t_{n+k}: k zeros, 1 .. n - k + 1, then k copies of
        n - k + 2 (the largest knot, u_max).
    """
    n_control, order = int(n_control), int(order)
    if order < 1:
        raise ValueError(f"B-spline order must be >= 1, got {order}")
    if n_control < order:
        raise ValueError(f"an order-{order} B-spline needs at least {order} control points, got {n_control}")
    n = n_control - 1
    i = np.arange(n + order + 1)
    return np.where(i < order, 0.0, np.where(i <= n, i - order + 1.0, float(n - order + 2)))


def basis_matrix(u: np.ndarray, knots: np.ndarray, order: int) -> np.ndarray:
    """Cox-de Boor basis N_{i,k}(u) (eqs 2-39, 2-40), right end closed.

    Args:
        u: (m,) parameters inside [t_{k-1}, t_{len(t)-k}].
        knots: (n + k + 1,) non-decreasing knots.
        order: k.

    Returns:
        (m, n + 1) matrix, row r holding N_{0,k}(u_r) .. N_{n,k}(u_r).
    """
    t = np.asarray(knots, dtype=float)
    u = np.atleast_1d(np.asarray(u, dtype=float)).reshape(-1)
    k = int(order)
    n_basis = len(t) - k
    if n_basis < 1:
        raise ValueError(f"{len(t)} knots are too few for order {k}")
    # order 1 (2-40): 1 on the half-open span [t_i, t_{i+1}); empty spans (t_i = t_{i+1}) stay 0.
    left, right = t[:-1], t[1:]
    N = ((u[:, None] >= left) & (u[:, None] < right)).astype(float)
    # close the right end: u = t_max belongs to the last non-empty span
    nonempty = np.nonzero(right > left)[0]
    if len(nonempty):
        last = nonempty[-1]
        at_end = u == right[last]
        N[at_end, :] = 0.0
        N[at_end, last] = 1.0
    for r in range(2, k + 1):  # raise the order (2-39), 0/0 := 0
        m = len(t) - r
        d1 = t[r - 1:r - 1 + m] - t[:m]          # t_{i+r-1} - t_i
        d2 = t[r:r + m] - t[1:1 + m]             # t_{i+r} - t_{i+1}
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(d1 > 0, (u[:, None] - t[:m]) / np.where(d1 > 0, d1, 1.0), 0.0)
            b = np.where(d2 > 0, (t[r:r + m] - u[:, None]) / np.where(d2 > 0, d2, 1.0), 0.0)
        N = a * N[:, :m] + b * N[:, 1:m + 1]
    return N[:, :n_basis]


def chord_length_parameters(points: np.ndarray, u_max: float = 1.0) -> np.ndarray:
    """Chord-length parameters of eq. 2-47: u_1 = 0, u_i / u_max = (chord length to P_i) / (total).

    Args:
        points: (j, d) waypoints (or (j,) scalars).
        u_max: the largest knot t_max of the curve to be fitted.

    Returns:
        (j,) non-decreasing parameters from 0 to u_max.
    """
    p = _as_points(points)
    if len(p) < 2:
        raise ValueError("chord-length parameters need at least two points")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    total = seg.sum()
    if not total > 0:
        raise ValueError("all points coincide: the chord length is zero")
    u = np.concatenate([[0.0], np.cumsum(seg)]) / total * u_max
    u[-1] = u_max
    return u


@dataclass(frozen=True)
class BSplineFit:
    """How a curve was fitted (attached to curves built by :meth:`BSplineCurve.fit`).

    Attributes:
        points: (j, d) waypoints that were fitted.
        parameters: (j,) chord-length parameters u_i (2-47), in [0, u_max].
        residuals: (j,) distance ||P(u_i) - P_i||, same units as the points.
        interpolating: True when n = j (2-44: the curve passes through every point).
    """

    points: np.ndarray
    parameters: np.ndarray
    residuals: np.ndarray
    interpolating: bool

    @property
    def max_residual(self) -> float:
        return float(np.max(self.residuals))

    @property
    def rms_residual(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


class BSplineCurve:
    """A B-spline curve P(u) = sum_j P_j N_{j,k}(u) (eq. 2-38) on open-uniform knots (2-41).

    Args:
        control_points: (n + 1, d) control points, or (n + 1,) for a scalar curve.
        order: k (degree k - 1), 1 <= k <= n + 1.
        knots: optional (n + k + 1,) knot vector; default the open-uniform knots of 2-41.

    The parameter runs over :attr:`domain` = (t_{k-1}, t_{n+1}) = (0, n - k + 2) for the default
    knots. Evaluation outside it (beyond a 1e-9 relative tolerance) raises ``ValueError``.

    Attributes:
        fit_info: a :class:`BSplineFit` when the curve came from :meth:`fit`, else None.
    """

    def __init__(self, control_points: np.ndarray, order: int, knots: np.ndarray | None = None) -> None:
        P = np.asarray(control_points, dtype=float)
        self._scalar = P.ndim == 1
        P = P[:, None] if P.ndim == 1 else P
        if P.ndim != 2 or len(P) < 1:
            raise ValueError(f"control_points must be (n, d) or (n,), got shape {np.shape(control_points)}")
        if not np.all(np.isfinite(P)):
            raise ValueError("control_points must be finite")
        order = int(order)
        if knots is None:
            t = open_uniform_knots(len(P), order)
        else:
            t = np.asarray(knots, dtype=float).reshape(-1)
            if order < 1 or len(t) != len(P) + order:
                raise ValueError(f"{len(P)} control points of order {order} need {len(P) + order} knots, "
                                 f"got {len(t)}")
            if np.any(np.diff(t) < 0):
                raise ValueError("knots must be non-decreasing")
            if not t[len(P)] > t[order - 1]:
                raise ValueError("the knot vector leaves an empty parameter domain")
        self._P = P
        self._k = order
        self._t = t
        self._derivs: dict[int, BSplineCurve] = {}
        self.fit_info: BSplineFit | None = None

    # ------------------------------------------------------------ properties

    @property
    def control_points(self) -> np.ndarray:
        """(n + 1, d) control points ((n + 1,) for a scalar curve)."""
        return self._P[:, 0].copy() if self._scalar else self._P.copy()

    @property
    def order(self) -> int:
        """k: the curve is piecewise polynomial of degree k - 1."""
        return self._k

    @property
    def degree(self) -> int:
        return self._k - 1

    @property
    def knots(self) -> np.ndarray:
        """(n + k + 1,) knot vector t_0 .. t_{n+k}."""
        return self._t.copy()

    @property
    def n_control(self) -> int:
        return len(self._P)

    @property
    def dim(self) -> int:
        """Dimension d of the control points (1 for a scalar curve)."""
        return self._P.shape[1]

    @property
    def domain(self) -> tuple[float, float]:
        """(t_{k-1}, t_{n+1}): the parameter interval of eq. 2-38."""
        return float(self._t[self._k - 1]), float(self._t[len(self._P)])

    @property
    def u_max(self) -> float:
        return self.domain[1]

    def __repr__(self) -> str:
        return f"BSplineCurve(n_control={self.n_control}, order={self._k}, dim={self.dim}, domain={self.domain})"

    # ------------------------------------------------------------ evaluation

    def basis(self, u: np.ndarray) -> np.ndarray:
        """N_{j,k}(u) for every control point; (m,) -> (m, n + 1)."""
        return basis_matrix(self._check_u(u), self._t, self._k)

    def __call__(self, u: np.ndarray | float) -> np.ndarray:
        """P(u); scalar u -> (d,), (m,) -> (m, d); a scalar curve drops the last axis."""
        u_arr = np.asarray(u, dtype=float)
        out = self.basis(u_arr.reshape(-1)) @ self._P
        return self._shape_out(out, u_arr)

    def derivative(self, u: np.ndarray | float, k: int = 1) -> np.ndarray:
        """The k-th derivative d^k P / du^k at u, same shapes as :meth:`__call__`.

        Uses the derivative curve (de Boor): order k - 1, control points
        (k - 1)(P_{i+1} - P_i) / (t_{i+k} - t_{i+1}), knots t_1 .. t_{n+k-1}.
        """
        k = int(k)
        if k < 0:
            raise ValueError(f"derivative order must be >= 0, got {k}")
        if k == 0:
            return self(u)
        u_arr = np.asarray(u, dtype=float)
        if k >= self._k:
            self._check_u(u_arr.reshape(-1))
            return self._shape_out(np.zeros((u_arr.size, self.dim)), u_arr)
        curve = self._derivative_curve(k)
        out = basis_matrix(self._check_u(u_arr.reshape(-1)), curve._t, curve._k) @ curve._P
        return self._shape_out(out, u_arr)

    def derivative_curve(self, k: int = 1) -> BSplineCurve:
        """The k-th derivative as a B-spline curve of order ``order - k`` (k < order)."""
        if not 0 < k < self._k:
            raise ValueError(f"derivative_curve needs 0 < k < order = {self._k}, got {k}")
        return self._derivative_curve(k)

    def _derivative_curve(self, k: int) -> BSplineCurve:
        if k not in self._derivs:
            base = self if k == 1 else self._derivative_curve(k - 1)
            P, t, kk = base._P, base._t, base._k
            denom = t[kk:kk + len(P) - 1] - t[1:len(P)]
            with np.errstate(divide="ignore", invalid="ignore"):
                Q = np.where(denom[:, None] > 0, (kk - 1) * np.diff(P, axis=0) / np.where(denom > 0, denom, 1)[:, None],
                             0.0)
            d = BSplineCurve.__new__(BSplineCurve)
            d._P, d._k, d._t, d._derivs, d._scalar, d.fit_info = Q, kk - 1, t[1:-1], {}, self._scalar, None
            self._derivs[k] = d
        return self._derivs[k]

    def _check_u(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_1d(np.asarray(u, dtype=float)).reshape(-1)
        lo, hi = self.domain
        tol = 1e-9 * max(1.0, hi - lo)
        if np.any(~np.isfinite(u)) or np.any(u < lo - tol) or np.any(u > hi + tol):
            bad = u[~((u >= lo - tol) & (u <= hi + tol))]
            raise ValueError(f"B-spline parameter outside its domain [{lo:g}, {hi:g}]: {bad[:3].tolist()}")
        return np.clip(u, lo, hi)

    def _shape_out(self, out: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = out.reshape((*u.shape, self.dim))
        return out[..., 0] if self._scalar else out

    def sample(self, m: int) -> np.ndarray:
        """P at m parameters evenly spread over the domain; (m, d)."""
        lo, hi = self.domain
        return self(np.linspace(lo, hi, int(m)))

    # ------------------------------------------------------------ fitting

    @classmethod
    def fit(cls, points: np.ndarray, n_control: int, order: int, fix_ends: bool = False) -> BSplineCurve:
        """Fit an order-k curve with n control points through j waypoints (thesis 2-42 .. 2-47).

        Args:
            points: (j, d) waypoints P_1 .. P_j (or (j,) scalars), in order along the path.
            n_control: n, the number of new control points B_1 .. B_n.
            order: k.
            fix_ends: also require P(0) = P_1 and P(u_max) = P_j exactly (B_1 = P_1, B_n = P_j,
                the other control points by least squares). The thesis's fit (False) minimises
                the residuals of all points alike, so the fitted curve may miss the first and
                last waypoints slightly; a planner's smoothed path must not (start and goal).

        Returns:
            the fitted curve, on open-uniform knots (2-41), with ``fit_info`` holding the
            chord-length parameters (2-47) and the residuals.

        Raises:
            ValueError: when 2 < k < n <= j (2-42) does not hold, when all waypoints coincide
                (zero chord length), or when the collocation matrix is rank deficient (the
                Schoenberg-Whitney condition fails for these parameters).
        """
        P = _as_points(points)
        j = len(P)
        n, k = int(n_control), int(order)
        if not (2 < k < n <= j):
            raise ValueError(
                f"the B-spline fit needs 2 < order < control points <= waypoints (thesis eq. 2-42); "
                f"got order {k}, {n} control points, {j} waypoints"
            )
        if not np.all(np.isfinite(P)):
            raise ValueError("waypoints must be finite")
        knots = open_uniform_knots(n, k)
        u = chord_length_parameters(P, float(knots[-1]))
        N = basis_matrix(u, knots, k)  # (j, n), eq. 2-43
        if fix_ends:
            # B_1 = P_1 and B_n = P_j; the open-uniform curve then passes through both ends
            rhs = P - np.outer(N[:, 0], P[0]) - np.outer(N[:, -1], P[-1])
            mid, _, rank, _ = np.linalg.lstsq(N[:, 1:-1], rhs, rcond=None)
            B = np.vstack([P[:1], mid, P[-1:]])
            rank += 2
        else:
            B, _, rank, _ = np.linalg.lstsq(N, P, rcond=None)
        if rank < n:
            raise ValueError(
                f"the fit's collocation matrix has rank {rank} < {n} control points: the chord-length "
                f"parameters leave a knot span without data (Schoenberg-Whitney); use fewer control points"
            )
        scalar = np.asarray(points).ndim == 1
        curve = cls(B[:, 0] if scalar else B, k, knots)
        residuals = np.linalg.norm(N @ B - P, axis=1)
        curve.fit_info = BSplineFit(points=P.copy(), parameters=u, residuals=residuals, interpolating=(n == j))
        return curve


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p[:, None]
    if p.ndim != 2:
        raise ValueError(f"points must be (j, d) or (j,), got shape {np.shape(points)}")
    return p

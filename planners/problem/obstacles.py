"""Obstacles in the arm's plane and signed distances from link segments to them.

Every obstacle gives the signed distance (m) from a batch of segments a-b to itself:
positive when apart, negative when they overlap. Link thickness is handled by the
caller (subtract the link radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Circle:
    """A disc. center_m: (x, y), m; radius_m: m."""

    center_m: tuple[float, float]
    radius_m: float
    kind: str = "circle"

    def segment_distance(self, a: np.ndarray, b: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance from segments a-b ((..., 2) each) to the disc, m; shape (...)."""
        c = np.asarray(self.center_m)
        return _point_segment_distance(c, a, b) - self.radius_m

    def to_dict(self) -> dict:
        return {"kind": self.kind, "center_m": list(self.center_m), "radius_m": self.radius_m}


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle with corners min_m = (x0, y0) and max_m = (x1, y1), m."""

    min_m: tuple[float, float]
    max_m: tuple[float, float]
    kind: str = "box"

    def segment_distance(self, a: np.ndarray, b: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance from segments a-b to the box, m; shape (...).

        Apart: the exact distance, attained at a segment end or a box corner.
        Overlapping: minus the deepest penetration of the segment, found by
        ternary search of the (convex) box signed distance along the segment; with
        ``depth=False`` an overlap is reported as 0 (enough for validity, much cheaper).
        """
        lo, hi = np.asarray(self.min_m, dtype=float), np.asarray(self.max_m, dtype=float)
        d = np.minimum(_point_box_sdf(a, lo, hi), _point_box_sdf(b, lo, hi))
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        for c in corners:
            d = np.minimum(d, _point_segment_distance(c, a, b))
        hit = _segment_hits_box(a, b, lo, hi)
        if np.any(hit):
            a, b = np.broadcast_arrays(a, b)
            d = np.array(d, dtype=float)
            d[hit] = -_deepest_inside(a[hit], b[hit], lo, hi) if depth else 0.0
        return d

    def to_dict(self) -> dict:
        return {"kind": self.kind, "min_m": list(self.min_m), "max_m": list(self.max_m)}


@dataclass(frozen=True)
class Floor:
    """The half-plane y < height_m is solid."""

    height_m: float
    kind: str = "floor"

    def segment_distance(self, a: np.ndarray, b: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance from segments a-b to the floor, m (exact, depth included); shape (...)."""
        return np.minimum(a[..., 1], b[..., 1]) - self.height_m

    def to_dict(self) -> dict:
        return {"kind": self.kind, "height_m": self.height_m}


Obstacle = Circle | Box | Floor


def _point_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    ac = c - a
    denom = np.sum(ab * ab, axis=-1)
    t = np.clip(np.sum(ac * ab, axis=-1) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)
    p = a + t[..., None] * ab
    return np.linalg.norm(c - p, axis=-1)


def _point_box_sdf(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    center, half = (lo + hi) / 2, (hi - lo) / 2
    d = np.abs(p - center) - half
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(np.max(d, axis=-1), 0.0)
    return outside + inside


def _segment_hits_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Liang-Barsky clip: does segment a-b meet the closed box?"""
    t0 = np.zeros(a.shape[:-1])
    t1 = np.ones(a.shape[:-1])
    ok = np.ones(a.shape[:-1], dtype=bool)
    d = b - a
    for k in range(2):
        dk = d[..., k]
        par = np.abs(dk) < 1e-15
        ok &= ~(par & ((a[..., k] < lo[k]) | (a[..., k] > hi[k])))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[k] - a[..., k]) / dk
            tb = (hi[k] - a[..., k]) / dk
        tmin = np.where(par, -np.inf, np.minimum(ta, tb))
        tmax = np.where(par, np.inf, np.maximum(ta, tb))
        t0 = np.maximum(t0, tmin)
        t1 = np.minimum(t1, tmax)
    return ok & (t0 <= t1)


def _deepest_inside(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Largest penetration depth along segments known to meet the box; (k, 2) -> (k,)."""
    left = np.zeros(a.shape[:-1])
    right = np.ones(a.shape[:-1])
    for _ in range(60):
        m1 = left + (right - left) / 3
        m2 = right - (right - left) / 3
        f1 = _point_box_sdf(a + m1[..., None] * (b - a), lo, hi)
        f2 = _point_box_sdf(a + m2[..., None] * (b - a), lo, hi)
        go_right = f1 > f2
        left = np.where(go_right, m1, left)
        right = np.where(go_right, right, m2)
    t = (left + right) / 2
    return np.maximum(-_point_box_sdf(a + t[..., None] * (b - a), lo, hi), 0.0)

"""Obstacles in the arm's plane and signed distances from link segments to them.

Every obstacle gives the signed distance (m) from a batch of segments a-b to itself:
positive when apart, negative when they overlap. Link thickness is handled by the
caller (subtract the link radius).

Each stock kind has one compiled scalar kernel (:func:`circle_segment_distance`,
:func:`box_segment_distance`, :func:`floor_segment_distance`); the batched
``segment_distance`` methods below and the certified motion check
(:mod:`planners.problem.motion`, which OMPL's callbacks call too) use these kernels, so the
formula exists once. Apart, every kernel returns the exact Euclidean distance (the
certified motion check relies on it: a distance is 1-Lipschitz in the segment's points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Circle:
    """A disc. center_m: (x, y), m; radius_m: m."""

    center_m: tuple[float, float]
    radius_m: float
    kind: str = "circle"

    def segment_distance(self, a: np.ndarray, b: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance from segments a-b ((..., 2) each) to the disc, m; shape (...)."""
        p = np.array([self.center_m[0], self.center_m[1], self.radius_m], dtype=float)
        return _batched(_circle_rows, p, a, b, depth)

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
        Overlapping: minus the deepest penetration of the segment (exact, see
        :func:`box_segment_distance`); with ``depth=False`` an overlap is reported as 0
        (enough for validity, cheaper).
        """
        p = np.array([self.min_m[0], self.min_m[1], self.max_m[0], self.max_m[1]], dtype=float)
        return _batched(_box_rows, p, a, b, depth)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "min_m": list(self.min_m), "max_m": list(self.max_m)}


@dataclass(frozen=True)
class Floor:
    """The half-plane y < height_m is solid."""

    height_m: float
    kind: str = "floor"

    def segment_distance(self, a: np.ndarray, b: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance from segments a-b to the floor, m (exact, depth included); shape (...)."""
        p = np.array([self.height_m], dtype=float)
        return _batched(_floor_rows, p, a, b, depth)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "height_m": self.height_m}


Obstacle = Circle | Box | Floor


def pack_obstacles(obstacles: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """Stock obstacles as arrays for the compiled kernels, and the others as they are.

    Returns (circles (m, 3): x, y, radius; boxes (m, 4): x0, y0, x1, y1; floors (m,): heights;
    others: obstacles of any other type, checked through their own ``segment_distance``).
    """
    circles, boxes, floors, others = [], [], [], []
    for ob in obstacles:
        t = type(ob)
        if t is Circle:
            circles.append([ob.center_m[0], ob.center_m[1], ob.radius_m])
        elif t is Box:
            boxes.append([ob.min_m[0], ob.min_m[1], ob.max_m[0], ob.max_m[1]])
        elif t is Floor:
            floors.append(ob.height_m)
        else:
            others.append(ob)
    return (np.array(circles, dtype=float).reshape(-1, 3), np.array(boxes, dtype=float).reshape(-1, 4),
            np.array(floors, dtype=float).reshape(-1), tuple(others))


# ----------------------------------------------------------------------------- compiled kernels


@njit(cache=True)
def point_segment_distance(cx, cy, ax, ay, bx, by):  # pragma: no cover - compiled
    """Distance from the point c to the segment a-b, m."""
    abx, aby = bx - ax, by - ay
    acx, acy = cx - ax, cy - ay
    denom = abx * abx + aby * aby
    t = (acx * abx + acy * aby) / (denom if denom > 0 else 1.0)
    t = min(max(t, 0.0), 1.0)
    dx, dy = cx - (ax + t * abx), cy - (ay + t * aby)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def point_box_sdf(px, py, x0, y0, x1, y1):  # pragma: no cover - compiled
    """Signed distance from a point to the box [x0, x1] x [y0, y1], m (negative inside)."""
    dx = abs(px - (x0 + x1) / 2) - (x1 - x0) / 2
    dy = abs(py - (y0 + y1) / 2) - (y1 - y0) / 2
    ox, oy = max(dx, 0.0), max(dy, 0.0)
    return math.sqrt(ox * ox + oy * oy) + min(max(dx, dy), 0.0)


@njit(cache=True)
def circle_segment_distance(cx, cy, r, ax, ay, bx, by):  # pragma: no cover - compiled
    """Signed distance from the segment a-b to the disc of centre c and radius r, m (exact)."""
    return point_segment_distance(cx, cy, ax, ay, bx, by) - r


@njit(cache=True)
def floor_segment_distance(h, ay, by):  # pragma: no cover - compiled
    """Signed distance from a segment with end heights ay, by to the floor y < h, m (exact)."""
    return min(ay, by) - h


@njit(cache=True)
def box_segment_distance(x0, y0, x1, y1, ax, ay, bx, by, depth):  # pragma: no cover - compiled
    """Signed distance from the segment a-b to the box [x0, x1] x [y0, y1], m.

    Apart: the exact distance between two disjoint convex sets, attained at a segment end
    (to the box) or at a box corner (to the segment). Meeting (Liang-Barsky clip to the
    closed box gives the parameter interval [t0, t1] inside): 0 when ``depth`` is False,
    else minus the deepest penetration. Inside the box the signed distance along the
    segment is the maximum of four affine functions of t (+-(x - cx) - hx, +-(y - cy) - hy),
    so its minimum over [t0, t1] lies at t0, t1 or where two of them cross: evaluating
    those candidates gives it exactly.
    """
    ux, uy = bx - ax, by - ay
    t0, t1 = 0.0, 1.0
    hit = True
    if abs(ux) < 1e-15:
        if ax < x0 or ax > x1:
            hit = False
    else:
        ta, tb = (x0 - ax) / ux, (x1 - ax) / ux
        t0 = max(t0, min(ta, tb))
        t1 = min(t1, max(ta, tb))
    if abs(uy) < 1e-15:
        if ay < y0 or ay > y1:
            hit = False
    else:
        ta, tb = (y0 - ay) / uy, (y1 - ay) / uy
        t0 = max(t0, min(ta, tb))
        t1 = min(t1, max(ta, tb))
    if hit and t0 <= t1:
        if not depth:
            return 0.0
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        hx, hy = (x1 - x0) / 2, (y1 - y0) / 2
        # the four affine pieces f_i(t) = c0[i] + c1[i] t (tuples: this allocates nothing, so the
        # certified check can call it from code compiled without reference counting)
        c0 = (ax - cx - hx, cx - ax - hx, ay - cy - hy, cy - ay - hy)
        c1 = (ux, -ux, uy, -uy)
        best = min(point_box_sdf(ax + t0 * ux, ay + t0 * uy, x0, y0, x1, y1),
                   point_box_sdf(ax + t1 * ux, ay + t1 * uy, x0, y0, x1, y1))
        for i in range(4):
            for j in range(i + 1, 4):
                dc = c1[i] - c1[j]
                if dc != 0.0:
                    t = (c0[j] - c0[i]) / dc
                    if t0 < t < t1:
                        best = min(best, point_box_sdf(ax + t * ux, ay + t * uy, x0, y0, x1, y1))
        return min(best, 0.0)
    d = min(point_box_sdf(ax, ay, x0, y0, x1, y1), point_box_sdf(bx, by, x0, y0, x1, y1))
    d = min(d, point_segment_distance(x0, y0, ax, ay, bx, by))
    d = min(d, point_segment_distance(x1, y0, ax, ay, bx, by))
    d = min(d, point_segment_distance(x1, y1, ax, ay, bx, by))
    d = min(d, point_segment_distance(x0, y1, ax, ay, bx, by))
    return d


@njit(cache=True)
def _circle_rows(p, a, b, depth, out):  # pragma: no cover - compiled
    for r in range(a.shape[0]):
        out[r] = circle_segment_distance(p[0], p[1], p[2], a[r, 0], a[r, 1], b[r, 0], b[r, 1])


@njit(cache=True)
def _box_rows(p, a, b, depth, out):  # pragma: no cover - compiled
    for r in range(a.shape[0]):
        out[r] = box_segment_distance(p[0], p[1], p[2], p[3], a[r, 0], a[r, 1], b[r, 0], b[r, 1], depth)


@njit(cache=True)
def _floor_rows(p, a, b, depth, out):  # pragma: no cover - compiled
    for r in range(a.shape[0]):
        out[r] = floor_segment_distance(p[0], a[r, 1], b[r, 1])


def _batched(rows, p: np.ndarray, a: np.ndarray, b: np.ndarray, depth: bool) -> np.ndarray:
    """Apply a compiled row kernel to segments a-b broadcast to a common (..., 2) shape."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    shape = a.shape[:-1]
    fa = np.ascontiguousarray(a.reshape(-1, 2))
    fb = np.ascontiguousarray(b.reshape(-1, 2))
    out = np.empty(fa.shape[0])
    rows(p, fa, fb, bool(depth), out)
    return out.reshape(shape) if shape else out[0]

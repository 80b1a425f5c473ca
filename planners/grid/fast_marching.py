"""``fast_marching``: the static objective's value function by the fast marching method, and its descent.

The static objective J = integral of c(q(s)) ds over joint-space arc length is a weighted
geodesic distance, so its value function from the goal, u(q) = min over valid paths q -> goal
of J, solves the eikonal equation |grad u| = c(q) in the valid region, u = 0 at the goal.
scikit-fmm (``skfmm.travel_time``, speed 1 / c, first- or second-order upwind stencil)
solves it on the joint grid q_lo + k h; invalid configurations are masked out, so the front
never enters them. Unlike a lattice search, whose value converges to the lattice metric's
optimum (a few percent above the continuous one, the stencil's distortion), u converges to
the continuous optimum as h -> 0 (first order near kinks and masks, second order where u is
smooth).

Source. The goal is generally between grid nodes, so the zero contour is the sphere
||q - goal|| = r0 (r0 = h, enough for a node inside it for n <= 3; larger for n > 3), given as
the signed distance phi = ||q - goal|| - r0; u is approximated by travel_time + c(goal) r0.

Zero rates. c is zero where every static torque vanishes (the arm hanging straight down,
length weight 0), where the speed 1 / c is infinite; c is floored at ``RATE_FLOOR`` x max c,
which changes any path's cost by at most that floor times its length (reported in the stats;
a smaller floor, 1e-9, made scikit-fmm leave the start's node unreached on two-link at 2 deg).

Path. From the start, steps of ``step_fraction`` x h against the gradient of u (second-order
Runge-Kutta on the normalised field), the gradient being interpolated (multilinear) from
finite differences over valid nodes only (one-sided next to a mask). The descent stops within
1.5 h of the goal, or when it stalls within 4 h of it: the source's neighbourhood, where
scikit-fmm's gradient is poorest (two-link at 6 deg oscillated there); a step there that does
not lower u is halved up to 5 times (far from the goal u can be flat where c ~ 0, so no such
test). It is joined to the goal by a straight segment, so the path starts and ends exactly
at the start and goal. The path is then checked with ``problem.path_valid`` and costed
with the exact closed form (``problem.path_static_cost_exact``); the status is exact only
when it is valid. When the gradient path cuts a corner of the valid set (shelf at 2 deg),
the planner falls back to a descent from node to neighbouring node of least u, each move
checked (:func:`descend_on_nodes`, ``stats["descent"] = "nodes"``).

Known limits of scikit-fmm (its issues 18, 28, 37, 80): order 2 can raise "Negative
discriminant" on rough speed fields (the planner then reruns order 1 and says so in the
stats); the value is least accurate right at the source (hence the straight join); the
upwind stencil uses axis neighbours only, so a passage only one node wide diagonally is
closed to the front.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.base import Budget, Plan, Planner, PlannerOptions, PlanStatus, register_planner
from planners.grid.lattice import NODE_CHUNK, check_grid_memory, lattice_shape
from planners.problem import Problem

RATE_FLOOR = 1e-6  # relative to max c: speed = 1 / max(c, RATE_FLOOR * max c)
# bytes per grid node: valid, rate/speed, phi (+mask), travel time (+mask) and scikit-fmm's own
# arrays (flags, heap index, distance), measured ~ 60 B on this version; gradients (n x 8 B)
FMM_BYTES_PER_NODE = 64


@dataclass(frozen=True)
class FastMarchingOptions(PlannerOptions):
    """Options of ``fast_marching``.

    Attributes:
        resolution_deg: grid spacing h on every joint, degrees (> 0).
        order: 1 or 2, the order of scikit-fmm's upwind stencil.
        step_fraction: descent step as a fraction of h (0 < f <= 1).
    """

    resolution_deg: float = 3.0
    order: int = 2
    step_fraction: float = 0.5

    def __post_init__(self) -> None:
        r = self.resolution_deg
        if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(r) or r <= 0:
            raise ValueError(f"resolution_deg must be a positive number of degrees, got {r!r}")
        if self.order not in (1, 2) or isinstance(self.order, bool):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        f = self.step_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not (0 < f <= 1):
            raise ValueError(f"step_fraction must be in (0, 1], got {f!r}")


@dataclass
class ValueField:
    """The value function of the static objective on the joint grid.

    Attributes:
        shape: nodes per axis; q_lo: (n,) rad, node k sits at q_lo + k h; h: spacing, rad.
        valid: (shape) bool node validity.
        u: (shape) float64 value to the goal, (N·m)^2·rad; inf where masked or unreached.
        order: the stencil order actually used (2 can fall back to 1).
        stats: seconds, floors, fallbacks.
    """

    shape: tuple[int, ...]
    q_lo: np.ndarray
    h: float
    valid: np.ndarray
    u: np.ndarray
    order: int
    stats: dict[str, Any] = field(default_factory=dict)

    def value(self, q: np.ndarray) -> float:
        """u at a configuration by multilinear interpolation over the finite corners; inf if none."""
        corners, w = self._corners(q)
        vals = self.u[tuple(corners.T)]
        ok = np.isfinite(vals)
        if not np.any(ok):
            return float("inf")
        w = w + 1e-12  # on a face or a node only some corners weigh: let the others count if those are masked
        return float(np.sum(w[ok] * vals[ok]) / np.sum(w[ok]))

    def _corners(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.shape)
        m = np.asarray(self.shape)
        x = (np.asarray(q, float) - self.q_lo) / self.h
        k0 = np.clip(np.floor(x).astype(np.int64), 0, np.maximum(m - 2, 0))
        t = np.clip(x - k0, 0.0, 1.0)
        bits = np.array(list(np.ndindex(*(2,) * n)), dtype=np.int64)
        corners = np.minimum(k0 + bits, m - 1)
        w = np.prod(np.where(bits == 1, t, 1.0 - t), axis=1)
        return corners, w


def evaluate_nodes(problem: Problem, shape: tuple[int, ...], q_lo: np.ndarray, h: float,
                   deadline: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validity (N,) bool and cost rate (N,) of every grid node, in chunks; raises TimeoutError at the deadline."""
    N = int(np.prod(shape, dtype=np.int64))
    valid = np.zeros(N, dtype=bool)
    rate = np.zeros(N)
    own = type(problem).is_valid is Problem.is_valid and type(problem).static_cost_rate is Problem.static_cost_rate
    for a in range(0, N, NODE_CHUNK):
        if deadline is not None and time.perf_counter() > deadline:
            raise TimeoutError
        idx = np.arange(a, min(a + NODE_CHUNK, N))
        q = q_lo + np.stack(np.unravel_index(idx, shape), axis=-1) * h
        if own:
            tau = problem.arm.static_torques(q)
            clear = problem.link_clearances(q, depth=False) if problem.obstacles else None
            valid[idx] = problem.valid_from(q, tau, clear)
            rate[idx] = problem.cost_rate_from(tau)
        else:
            valid[idx] = problem.is_valid(q)
            rate[idx] = problem.static_cost_rate(q)
    return valid, rate


def value_function(problem: Problem, resolution_rad: float, order: int = 2,
                   deadline: float | None = None, align_goal: bool = True) -> ValueField:
    """u on the grid of spacing ``resolution_rad`` (see the module docstring). Raises ValueError if too large.

    ``align_goal``: the grid is q_goal + k h (inside the bounds), so the source sits on a node and
    looks the same at every spacing; its error is then a smooth function of h, which Richardson's
    extrapolation needs (with nodes at q_min + k h the 4.5 / 3 / 2 deg values on thesis-lift were
    not monotone). False: nodes at q_min + k h, like the lattice.
    """
    import skfmm

    t0 = time.perf_counter()
    h = float(resolution_rad)
    qmin, qmax, goal = (np.asarray(x, float) for x in (problem.q_min, problem.q_max, problem.goal))
    q_lo = goal - np.floor((goal - qmin) / h + 1e-9) * h if align_goal else qmin.copy()
    shape = lattice_shape(q_lo, qmax, h)
    check_grid_memory(shape, FMM_BYTES_PER_NODE + 8 * len(shape), "fast marching grid")
    valid, rate = evaluate_nodes(problem, shape, q_lo, h, deadline)
    t_nodes = time.perf_counter() - t0
    n = len(shape)
    r0 = h * max(1.0, 0.5 * math.sqrt(n) * 1.01)
    axes = [q_lo[a] + np.arange(shape[a]) * h - problem.goal[a] for a in range(n)]
    d2 = np.zeros(shape)
    for a in range(n):
        sh = [1] * n
        sh[a] = shape[a]
        d2 = d2 + axes[a].reshape(sh) ** 2
    phi = np.sqrt(d2) - r0
    del d2
    vmask = valid.reshape(shape)
    cmax = float(rate[valid].max()) if valid.any() else 1.0
    floor = RATE_FLOOR * cmax if cmax > 0 else 1.0
    speed = 1.0 / np.maximum(rate.reshape(shape), floor)
    speed[~vmask] = 1.0  # masked anyway; keeps the array finite
    phi_m = np.ma.MaskedArray(phi, mask=~vmask)
    used = int(order)
    fallback = ""
    try:
        t = skfmm.travel_time(phi_m, speed, dx=h, order=used)
    except (RuntimeError, ValueError) as exc:
        if used == 1:
            raise
        fallback = str(exc)
        used = 1
        t = skfmm.travel_time(phi_m, speed, dx=h, order=1)
    del phi, phi_m, speed
    u = np.ma.filled(np.ma.masked_invalid(t), np.inf).astype(np.float64)
    u[~vmask] = np.inf
    c_goal = float(problem.static_cost_rate(problem.goal))
    u = np.where(np.isfinite(u), u + c_goal * r0, np.inf)
    stats = {"fmm_time_s": time.perf_counter() - t0 - t_nodes, "node_time_s": t_nodes,
             "grid_nodes": int(valid.size), "grid_shape": list(shape), "valid_fraction": float(valid.mean()),
             "source_radius_rad": r0, "rate_floor": floor, "order_used": used}
    if fallback:
        stats["order_fallback"] = f"order 2 failed ({fallback}); order 1 used"
    return ValueField(shape=tuple(shape), q_lo=q_lo, h=h, valid=vmask, u=u, order=used, stats=stats)


def _gradient(u: np.ndarray, h: float) -> list[np.ndarray]:
    """Finite-difference gradient of u over finite values: central, one-sided next to inf, 0 where neither.

    nan where u itself is not finite. With errors silenced: inf - inf is dropped by the mask.
    """
    out = []
    for a in range(u.ndim):
        fin = np.isfinite(u)
        up = np.full(u.shape, np.nan)
        dn = np.full(u.shape, np.nan)
        sl_hi = [slice(None)] * u.ndim
        sl_lo = [slice(None)] * u.ndim
        sl_hi[a] = slice(1, None)
        sl_lo[a] = slice(None, -1)
        hi, lo = tuple(sl_hi), tuple(sl_lo)
        both = fin[hi] & fin[lo]
        with np.errstate(invalid="ignore"):
            diff = np.where(both, u[hi] - u[lo], np.nan) / h  # (u[k+1] - u[k]) / h at k in lo
        up[lo] = diff  # forward difference at k
        dn[hi] = diff  # backward difference at k+1
        g = np.where(np.isnan(up), dn, np.where(np.isnan(dn), up, 0.5 * (up + dn)))
        g[np.isnan(g)] = 0.0  # both neighbours on this axis masked: the front cannot move along it here
        g[~fin] = np.nan
        out.append(g)
    return out


class _Descent:
    """Multilinear interpolation of the gradient field, over corners where it is defined."""

    def __init__(self, field_: ValueField) -> None:
        self.f = field_
        self.g = np.stack(_gradient(field_.u, field_.h), axis=-1)  # shape + (n,)

    def direction(self, q: np.ndarray) -> np.ndarray | None:
        corners, w = self.f._corners(q)
        gv = self.g[tuple(corners.T)]  # (2^n, n)
        ok = np.all(np.isfinite(gv), axis=1)
        if not np.any(ok):
            return None
        w = w + 1e-12  # see ValueField.value
        gr = (w[ok, None] * gv[ok]).sum(axis=0) / np.sum(w[ok])
        nrm = float(np.linalg.norm(gr))
        if nrm <= 0 or not np.isfinite(nrm):
            return None
        return -gr / nrm


def descend(problem: Problem, field_: ValueField, step_fraction: float = 0.5,
            deadline: float | None = None) -> tuple[np.ndarray | None, str]:
    """The path from the start down u to the goal, (k, n) rad, or (None, reason)."""
    h = field_.h
    step = step_fraction * h
    desc = _Descent(field_)
    q = np.asarray(problem.start, float).copy()
    goal = np.asarray(problem.goal, float)
    pts = [q.copy()]
    u0 = field_.value(q)
    length_bound = 4.0 * u0 / max(field_.stats.get("rate_floor", 1e-12), 1e-300)
    max_steps = int(min(length_bound / step, 50 * sum(field_.shape) / step_fraction)) + 10
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    u_cur = u0
    for it in range(max_steps):
        if np.linalg.norm(q - goal) <= 1.5 * h:
            break
        if deadline is not None and it % 64 == 0 and time.perf_counter() > deadline:
            return None, "time limit reached during the descent"
        d1 = desc.direction(q)
        if d1 is None:
            return None, f"the descent met no defined gradient at {np.round(np.rad2deg(q), 3).tolist()} deg"
        near = np.linalg.norm(q - goal) <= 4.0 * h
        s_ = step
        for _ in range(5 if near else 1):
            mid = np.clip(q + 0.5 * s_ * d1, lo, hi)
            d2 = desc.direction(mid)
            qn = np.clip(q + s_ * (d2 if d2 is not None else d1), lo, hi)
            u_new = field_.value(qn)
            if not near or u_new < u_cur:
                break
            s_ *= 0.5  # near the source u must decrease: halve the step when it does not
        else:
            break  # stalled in the source's neighbourhood, where u is least accurate: join straight
        q, u_cur = qn, u_new
        pts.append(q.copy())
    else:
        return None, f"the descent did not reach the goal within {max_steps} steps"
    pts.append(goal.copy())
    return np.asarray(pts), ""


def descend_on_nodes(problem: Problem, field_: ValueField, deadline: float | None = None
                     ) -> tuple[np.ndarray | None, str]:
    """The fallback path: from node to neighbouring node (3^n - 1 stencil) of least u, each move checked.

    Starts with a straight join from the start to its valid neighbour node of least u and ends
    with one to the goal; every move is a ``problem.motion_valid`` motion and lowers u, so it
    terminates. Coarser than the gradient path (zig-zags at the lattice's angles).
    """
    f = field_
    n = len(f.shape)
    m = np.asarray(f.shape)
    steps = np.array(list(np.ndindex(*(3,) * n)), dtype=np.int64) - 1
    steps = steps[np.any(steps != 0, axis=1)]
    goal = np.asarray(problem.goal, float)
    start = np.asarray(problem.start, float)
    corners, _ = f._corners(start)
    cand = [c for c in corners if np.isfinite(f.u[tuple(c)])
            and bool(problem.motion_valid(start, f.q_lo + c * f.h))]
    if not cand:
        return None, "no grid node next to the start can be joined to it by a valid motion"
    k = min(cand, key=lambda c: f.u[tuple(c)])
    pts = [start, f.q_lo + k * f.h]
    for it in range(int(np.prod(m))):
        if deadline is not None and it % 64 == 0 and time.perf_counter() > deadline:
            return None, "time limit reached during the descent"
        q = f.q_lo + k * f.h
        if np.linalg.norm(q - goal) <= 1.5 * f.h and bool(problem.motion_valid(q, goal)):
            break
        nb = k + steps
        inside = np.all((nb >= 0) & (nb < m), axis=1)
        nb = nb[inside]
        un = f.u[tuple(nb.T)]
        order = np.argsort(un)
        moved = False
        for i in order:
            if not (un[i] < f.u[tuple(k)]):
                break
            qn = f.q_lo + nb[i] * f.h
            if bool(problem.motion_valid(q, qn)):
                k = nb[i]
                pts.append(qn)
                moved = True
                break
        if not moved:
            return None, f"the node descent is stuck at {np.round(np.rad2deg(q), 3).tolist()} deg"
    pts.append(goal.copy())
    return np.asarray(pts), ""


@register_planner
class FastMarchingPlanner(Planner):
    """Fast marching on the joint grid (scikit-fmm), then steepest descent: converges to the continuous optimum.

    Not exact on a discretisation in the lattice sense: its cost approaches the continuous
    optimum of the static objective as the spacing shrinks (see the module docstring).
    """

    name = "fast_marching"
    Options = FastMarchingOptions

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        o = self.options
        t0 = time.perf_counter()
        deadline = budget.deadline(t0)
        try:
            fld = value_function(problem, float(np.deg2rad(o.resolution_deg)), o.order, deadline)
        except TimeoutError:
            return Plan(status=PlanStatus.TIMEOUT,
                        message=f"time limit ({budget.time_limit_s:g} s) reached while evaluating the grid")
        stats: dict[str, Any] = {**fld.stats, "resolution_deg": float(o.resolution_deg), "order": o.order}
        u_start = fld.value(problem.start)
        stats["u_start"] = u_start
        if not np.isfinite(u_start):
            return Plan(status=PlanStatus.FAILED, stats=stats,
                        message=f"start and goal are not connected on the {o.resolution_deg:g} deg grid: "
                                "the front from the goal never reached the start's cell (u is infinite there)")
        if time.perf_counter() > deadline:
            return Plan(status=PlanStatus.TIMEOUT, stats=stats,
                        message=f"time limit ({budget.time_limit_s:g} s) reached after the fast marching")
        t1 = time.perf_counter()
        path, why = descend(problem, fld, o.step_fraction, deadline)
        stats["descent_time_s"] = time.perf_counter() - t1
        if path is None:
            status = PlanStatus.TIMEOUT if "time limit" in why else PlanStatus.FAILED
            return Plan(status=status, stats=stats, message=why)
        stats["descent"] = "gradient"
        if not problem.path_valid(path):
            # the interpolated gradient cut a corner of the valid set: fall back to the node descent
            stats["gradient_path_cost"] = problem.path_static_cost_exact(path)
            path, why = descend_on_nodes(problem, fld, deadline)
            stats["descent"] = "nodes"
            if path is None or not problem.path_valid(path):
                return Plan(status=PlanStatus.FAILED, stats=stats,
                            message="neither the gradient path (it cuts a corner of the valid set) nor the node "
                                    f"descent is a valid motion{': ' + why if why else ''}; try a finer resolution")
        cost = problem.path_static_cost_exact(path)
        stats["descent_points"] = len(path)
        return Plan(status=PlanStatus.EXACT, waypoints=path, cost=cost, stats=stats)

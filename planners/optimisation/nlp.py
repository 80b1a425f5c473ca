"""The collocation NLP's data: its shape key, the back-offs, the numbers of one call, the builder that
declares variables and constraints, and the layout that evaluates a built NLP's bounds per call.

:mod:`planners.optimisation.transcription` builds the NLP of each mode with these, and
:mod:`planners.optimisation.separation` adds the obstacles' separating lines to the same builder.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.base import PlannerOptionError
from planners.problem.obstacles import Box, Circle, Floor

if TYPE_CHECKING:
    from planners.optimisation.options import CollocationOptions
    from planners.problem import Problem

def obstacle_kinds(problem: Any) -> tuple[str, ...]:
    """The obstacle layout's signature: the kinds in order (the NLP's structure depends on it)."""
    kinds = []
    for ob in problem.obstacles:
        if not isinstance(ob, Circle | Box | Floor):
            raise PlannerOptionError(f"collocation cannot handle obstacle kind {getattr(ob, 'kind', ob)!r}")
        kinds.append("circle" if isinstance(ob, Circle) else "box" if isinstance(ob, Box) else "floor")
    return tuple(kinds)


Bounds = Callable[["CallData"], tuple[Any, Any]]
#: rad the NLP's joint bounds are pulled in by (not the start and goal, which may sit on a bound): Ipopt
#: relaxes every bound by 1e-8 max(1, |bound|) (its ``bound_relax_factor``), up to 3.2e-8 rad here, and a
#: configuration beyond a joint bound is invalid however little; without the guard such an excursion
#: cost a back-off re-solve (two-link, N = 100, from dijkstra's path)
Q_GUARD_RAD = 1e-7


@dataclass(frozen=True)
class ShapeKey:
    """What the NLP's graph depends on; equal keys share one NLP."""

    mode: str
    n: int
    N: int
    hs: bool
    segment_checks: int
    elastic: bool
    obstacles: tuple[str, ...]
    q_bounded: bool
    qd_limited: bool
    qdd_limited: bool

    @classmethod
    def of(cls, problem: Problem, opt: CollocationOptions) -> ShapeKey:
        dyn = opt.mode == "dynamic"
        return cls(
            mode=opt.mode, n=problem.n, N=opt.N, hs=dyn and opt.scheme == "hermite_simpson",
            segment_checks=opt.segment_checks, elastic=opt.elastic_weight > 0, obstacles=obstacle_kinds(problem),
            q_bounded=bool(np.all(np.isfinite(np.concatenate([problem.q_min, problem.q_max])))),
            qd_limited=dyn and problem.qd_max is not None,
            qdd_limited=dyn and opt.acceleration_limits and problem.qdd_max is not None,
        )


@dataclass
class Backoff:
    """How far the limits are pulled in at the collocation points after a dense overshoot, per joint.

    Attributes:
        tau, qd, qdd: fractions of tau_max, qd_max, qdd_max given up (0 = none), each (n,).
        q_rad: rad taken off both joint bounds, (n,).
    """

    tau: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    q_rad: np.ndarray

    @classmethod
    def none(cls, n: int) -> Backoff:
        return cls(*(np.zeros(n) for _ in range(4)))


@dataclass
class CallData:
    """The numbers of one solve: the problem, the margins and what follows from them."""

    problem: Problem
    opt: CollocationOptions
    backoff: Backoff
    K: int = 0
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # time (s) or path fraction of each column
    chk_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    arm_r: float = 0.0
    s_ref: float = 1.0  # static mode: the guess's segment length, rad

    @property
    def tau_lim(self) -> np.ndarray:
        """Allowed |tau_j| / tau_max_j at the collocation points."""
        return (1.0 - self.opt.torque_margin) * (1.0 - self.backoff.tau)

    @property
    def vmax(self) -> np.ndarray:
        p = self.problem
        if p.qd_max is None:
            return np.full(p.n, np.inf)
        return p.qd_max * (1.0 - self.opt.speed_margin) * (1.0 - self.backoff.qd)

    @property
    def amax(self) -> np.ndarray:
        p = self.problem
        if p.qdd_max is None or not self.opt.acceleration_limits:
            return np.full(p.n, np.inf)
        return p.qdd_max * (1.0 - self.opt.speed_margin) * (1.0 - self.backoff.qdd)

    @property
    def q_lo(self) -> np.ndarray:
        """The joint bounds the NLP keeps (rad): the problem's, pulled in by the back-off and ``Q_GUARD_RAD``."""
        return self.problem.q_min + self.backoff.q_rad + Q_GUARD_RAD

    @property
    def q_hi(self) -> np.ndarray:
        return self.problem.q_max - self.backoff.q_rad - Q_GUARD_RAD


@dataclass
class _Group:
    """A block of constraints, for reporting which one is violated (rows x cols)."""

    name: str
    start: int
    rows: int
    cols: int
    scale: Callable[[CallData], Any]  # multiply the scaled violation by this to get physical units
    unit: str
    row_label: str  # "joint", "link", ...
    col_times: Callable[[CallData], np.ndarray] | None  # time (s) or path fraction of each column


class Builder:
    """Decision vector, parameters and constraint bookkeeping of one NLP graph."""

    def __init__(self) -> None:
        self.vars: list[tuple[str, int, int, Bounds]] = []
        self.blocks: dict[str, tuple[int, int, int]] = {}
        self.size = 0
        self.params: dict[str, Any] = {}
        self.cons: list[tuple[Any, int, int, int, Bounds]] = []
        self.gsize = 0
        self.groups: list[_Group] = []

    def var(self, name: str, rows: int, cols: int, bounds: Bounds) -> None:
        self.vars.append((name, rows, cols, bounds))
        self.blocks[name] = (self.size, rows, cols)
        self.size += rows * cols

    def make_x(self) -> Any:
        import casadi as ca

        self.x = ca.MX.sym("x", self.size)
        return self.x

    def get(self, name: str) -> Any:
        import casadi as ca

        off, r, c = self.blocks[name]
        return ca.reshape(self.x[off:off + r * c], r, c)

    def param(self, name: str, size: int) -> Any:
        """The parameter ``name`` (a column of ``size``), created on first use."""
        import casadi as ca

        if name not in self.params:
            self.params[name] = ca.MX.sym(name, size)
        return self.params[name]

    def con(self, expr: Any, bounds: Bounds, name: str = "", scale: Callable[[CallData], Any] | None = None,
            unit: str = "", row_label: str = "", col_times: Callable[[CallData], np.ndarray] | None = None) -> None:
        import casadi as ca

        r, c = expr.shape
        self.cons.append((ca.vec(expr), self.gsize, r, c, bounds))
        if name:
            self.groups.append(_Group(name, self.gsize, r, c, scale or (lambda d: 1.0), unit, row_label, col_times))
        self.gsize += r * c


def _full(v: Any, r: int, c: int) -> np.ndarray:
    """A bound given as a scalar, (r,) per row, or (r, c), as an (r, c) array."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    return np.broadcast_to(a, (r, c))


@dataclass
class Layout:
    """One NLP graph (built once per :class:`ShapeKey`) and how to fill in a call's numbers."""

    key: ShapeKey
    x: Any
    p: Any
    f: Any
    g: Any
    f_phys: Any  # casadi.Function (x, p) -> physical objective
    vars: list[tuple[str, int, int, Bounds]]
    blocks: dict[str, tuple[int, int, int]]
    params: dict[str, tuple[int, int]]  # name -> (offset, size)
    cons: list[tuple[int, int, int, Bounds]]
    groups: list[_Group]
    sep_specs: list[tuple]
    fracs: tuple[float, ...] = ()  # check fractions inside every interval (dynamic mode)

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    def block(self, xval: np.ndarray, name: str) -> np.ndarray:
        off, r, c = self.blocks[name]
        return np.asarray(xval[off:off + r * c]).reshape(c, r).T  # column-major, as CasADi

    def set_x0(self, x0: np.ndarray, name: str, value: np.ndarray) -> None:
        off, r, c = self.blocks[name]
        x0[off:off + r * c] = _full(value, r, c).T.reshape(-1)

    def bounds(self, d: CallData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """lbx, ubx, lbg, ubg of this call."""
        lbx, ubx = np.empty(self.nx), np.empty(self.nx)
        for name, r, c, fn in self.vars:
            lo, hi = fn(d)
            off = self.blocks[name][0]
            lbx[off:off + r * c] = _full(lo, r, c).T.reshape(-1)
            ubx[off:off + r * c] = _full(hi, r, c).T.reshape(-1)
        lbg, ubg = np.empty(self.ng), np.empty(self.ng)
        for off, r, c, fn in self.cons:
            lo, hi = fn(d)
            lbg[off:off + r * c] = _full(lo, r, c).T.reshape(-1)
            ubg[off:off + r * c] = _full(hi, r, c).T.reshape(-1)
        return lbx, ubx, lbg, ubg

    def pvec(self, values: dict[str, Any]) -> np.ndarray:
        p = np.zeros(int(self.p.numel()))
        for name, (off, size) in self.params.items():
            p[off:off + size] = np.asarray(values[name], dtype=float).reshape(-1)
        return p

    def diagnose(self, d: CallData, xval: np.ndarray | None, gval: np.ndarray | None,
                 lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> str:
        """The worst violated constraint group at an iterate, in words and physical units."""
        if xval is None or gval is None or len(self.groups) == 0:
            return ""
        viol = np.maximum(np.maximum(lbg - gval, gval - ubg), 0.0)
        worst, worst_v = None, 0.0
        for grp in self.groups:
            v = viol[grp.start:grp.start + grp.rows * grp.cols].reshape(grp.cols, grp.rows).T
            sc = grp.scale(d)
            vp = v * (np.asarray(sc, dtype=float).reshape(-1, 1) if np.ndim(sc) else sc)
            if vp.size and vp.max() > worst_v:
                i, j = np.unravel_index(int(np.argmax(vp)), vp.shape)
                worst_v = float(vp[i, j])
                worst = (grp, int(i), int(j), int(np.sum(v > 1e-6)))
        bv = np.maximum(np.maximum(lbx - xval, xval - ubx), 0.0)
        bound = f"variable bounds violated by {bv.max():.3g}" if bv.size and bv.max() > 1e-6 else ""
        if worst is None or worst_v < 1e-6:
            return bound
        grp, i, j, count = worst
        where = ""
        ct = grp.col_times(d) if grp.col_times is not None else None
        if ct is not None and j < len(ct):
            where = (f" at t = {ct[j]:.3f} s" if self.key.mode == "dynamic" else f" {100 * ct[j]:.0f} % along the path")
        label = f"{grp.row_label} {i + 1}" if grp.rows > 1 or grp.row_label == "joint" else grp.row_label
        return (f"the {grp.name} is broken ({label}{where}) by {worst_v:.4g} {grp.unit}, "
                f"{count} such constraint(s) in all" + (f"; {bound}" if bound else ""))

    def diagnose_slack(self, xval: np.ndarray) -> str:
        """Which link goes through which obstacle, by how much (elastic mode)."""
        worst = max((k for k in self.blocks if k.startswith("slack_")), key=lambda k: np.max(self.block(xval, k)),
                    default=None)
        if worst is None:
            return ""
        v = self.block(xval, worst)[0]
        _, o, li = worst.split("_")
        return f"link {int(li[1:]) + 1} passes through obstacle {int(o[1:]) + 1} by up to {np.max(v):.3g} m"

    def elastic_slack(self, xval: np.ndarray) -> float:
        slack = [np.max(self.block(xval, k)) for k in self.blocks if k.startswith("slack_")]
        return float(max(slack)) if slack else 0.0

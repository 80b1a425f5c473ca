"""OMPL's sampling-based planners (RRT*, RRT-Connect, Informed RRT*, ...) behind the liftbench interface.

Every planner in :data:`OMPL_PLANNERS` plans in the n-D joint box (an OMPL
``RealVectorStateSpace`` with bounds ``problem.q_min .. problem.q_max``) through the same
adapter, :class:`OmplPlanner`:

- **Validity** is the problem's: inside the joint bounds, static torques within limits, no
  link touching an obstacle. A motion qa -> qb is checked by a Python ``MotionValidator``
  that samples it exactly as :meth:`Problem.motion_valid` does (both ends plus points no
  more than ``problem.motion_resolution_rad`` apart in the inf-norm), one call per motion,
  by a compiled kernel whose constants come from the Problem and its arm
  (:meth:`PlanarArm.gravity_coefficients` in the closed form of
  :meth:`PlanarArm.static_torques`, link lengths, obstacle parameters, link radius). The
  kernel repeats the arithmetic of ``Problem.is_valid`` and ``planners.problem.obstacles`` in scalar
  form and is tested to give the same answer on thousands of random states and motions; it
  exists because ``Problem.collision_free`` takes 1-15 ms per call with a box (its depth
  search), and OMPL asks thousands of times. Obstacles of other kinds go to
  ``Problem.collision_free`` itself. ``motion_check="ompl"`` uses OMPL's own discrete motion
  validator instead, calling the per-state checker at a resolution set with
  ``setStateValidityCheckingResolution`` so that the L2 step, hence the inf-norm step, is at
  most the problem's.
- **Objective** ``static`` is the static torque objective of the lattice planners,
  integral of ||W tau_g(q)||^2 + length_weight over joint-space arc length, as a Python
  subclass of ``OptimizationObjective`` overriding ``motionCost`` with the exact closed form
  of :meth:`Problem.segment_static_cost_exact` (the one compiled closed form, planners.problem.static_cost). A
  subclass of ``StateCostIntegralObjective`` overriding ``stateCost`` would be silently
  ignored by ompl 2.0.1 (the planner optimises path length). ``length`` is OMPL's built-in
  ``PathLengthOptimizationObjective`` (no Python in the loop).
- **Seed**: ``ompl.util.RNG.setSeed(budget.seed + 1)`` before any OMPL object is built (OMPL
  rejects 0). A run is repeatable when it stops on ``budget.max_iterations``; a run that stops
  on time depends on the machine's speed.
- **Anytime progress**: ompl 2.0.1's Python bindings cannot take an intermediate-solution
  callback, so the termination condition (evaluated by the planner once per iteration)
  polls the planner's best cost and records (seconds, cost) every time it improves.
- **Status**: OMPL's ``PlannerStatus`` is kept in ``stats["ompl_status"]``. An exact
  solution is ``exact``. OMPL's approximate solution (a path to the tree state closest to
  the goal, which does not reach it) is ``timeout`` with no waypoints (the partial path is in
  ``stats["approximate_waypoints"]``), or ``approximate`` with that path if the option
  ``accept_approximate`` is set. No solution is ``timeout``; a crash or abort is ``failed``.
- **Console**: OMPL's log level is ``LOG_ERROR`` during a solve unless ``budget.verbose``
  (then ``LOG_DEBUG``), and restored afterwards. Every OMPL object lives inside one solve
  call and is released before it returns, so that nanobind finds nothing leaked at
  interpreter exit (its "leaked instances" report comes from OMPL objects still alive at
  shutdown, e.g. kept in module globals).

Planners left out of the table, and why: ``PRM``/``PRMstar`` hang with Python callbacks
(measured; they grow the roadmap in a second thread, which needs the GIL the solving thread
holds); the ``KPIECE`` family needs ``checkMotion`` with a last-valid state, which a
Python motion validator cannot fill in; ``FMT``/``BFMT`` work on a fixed sample count, not a
time budget. :func:`register_ompl_planner` adds others.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from planners.base import (
    Budget,
    Plan,
    Planner,
    PlannerError,
    PlannerOptionError,
    PlannerOptions,
    PlanStatus,
    register_planner,
)
from planners.problem import Problem
from planners.problem.static_cost import pair_weights as _pair_weights
from planners.problem.static_cost import segment_cost as _segment_cost_nb
from planners.problem.static_cost import segment_cost_py as _segment_cost_py

try:  # the kernels below run as plain Python without numba, only slower
    import numba
except ImportError:  # pragma: no cover - numba is a dependency of the grid planners too
    numba = None


def _jit(f: Callable) -> Callable:
    return numba.njit(cache=True)(f) if numba is not None else f


OBJECTIVES = ("static", "length")
MOTION_CHECKS = ("problem", "ompl")
_BOUND_TOL = 1e-12  # as Problem.in_bounds


# ---------------------------------------------------------------- kernels
#
# Plain functions of floats and tuples, compiled by numba when it is available. They read the
# physics from arrays built by :class:`_ProblemKernels` out of the Problem and its PlanarArm.


def _point_segment_distance(cx: float, cy: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from point c to segment a-b, m (as planners.problem.obstacles._point_segment_distance)."""
    abx, aby = bx - ax, by - ay
    acx, acy = cx - ax, cy - ay
    denom = abx * abx + aby * aby
    t = (acx * abx + acy * aby) / (denom if denom > 0 else 1.0)
    t = min(max(t, 0.0), 1.0)
    dx, dy = cx - (ax + t * abx), cy - (ay + t * aby)
    return math.sqrt(dx * dx + dy * dy)


def _point_box_sdf(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    """Signed distance from a point to the box, m (as planners.problem.obstacles._point_box_sdf)."""
    dx = abs(px - (x0 + x1) / 2) - (x1 - x0) / 2
    dy = abs(py - (y0 + y1) / 2) - (y1 - y0) / 2
    ox, oy = max(dx, 0.0), max(dy, 0.0)
    return math.sqrt(ox * ox + oy * oy) + min(max(dx, dy), 0.0)


def _segment_hits_box(ax: float, ay: float, bx: float, by: float, lo: tuple, hi: tuple) -> bool:
    """Liang-Barsky: does segment a-b meet the closed box (as planners.problem.obstacles._segment_hits_box)?"""
    t0, t1 = 0.0, 1.0
    for a_k, d_k, lo_k, hi_k in ((ax, bx - ax, lo[0], hi[0]), (ay, by - ay, lo[1], hi[1])):
        if abs(d_k) < 1e-15:
            if a_k < lo_k or a_k > hi_k:
                return False
        else:
            ta, tb = (lo_k - a_k) / d_k, (hi_k - a_k) / d_k
            t0 = max(t0, min(ta, tb))
            t1 = min(t1, max(ta, tb))
    return t0 <= t1


def _links_clear(xs: np.ndarray, ys: np.ndarray, circles: np.ndarray, boxes: np.ndarray, floors: np.ndarray,
                 link_radius: float) -> bool:
    """Every link segment (xs[i], ys[i]) - (xs[i+1], ys[i+1]) is clear of every obstacle by more than link_radius.

    Problem.collision_free's test (segment distance - link radius > 0), for link_radius >= 0:
    a segment that meets a box is in collision whatever its depth, so the depth is not computed.
    """
    for i in range(len(xs) - 1):
        ax, ay, bx, by = xs[i], ys[i], xs[i + 1], ys[i + 1]
        for c in range(circles.shape[0]):
            d = _point_segment_distance(circles[c, 0], circles[c, 1], ax, ay, bx, by) - circles[c, 2]
            if not (d - link_radius > 0):
                return False
        for f in range(floors.shape[0]):
            if not (min(ay, by) - floors[f] - link_radius > 0):
                return False
        for m in range(boxes.shape[0]):
            x0, y0, x1, y1 = boxes[m, 0], boxes[m, 1], boxes[m, 2], boxes[m, 3]
            if _segment_hits_box(ax, ay, bx, by, (x0, y0), (x1, y1)):
                return False
            d = min(_point_box_sdf(ax, ay, x0, y0, x1, y1), _point_box_sdf(bx, by, x0, y0, x1, y1))
            for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
                d = min(d, _point_segment_distance(cx, cy, ax, ay, bx, by))
            if not (d - link_radius > 0):
                return False
    return True


def _motion_ok_py(k: np.ndarray, tau_max: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray, resolution: float,
                  lengths: np.ndarray, circles: np.ndarray, boxes: np.ndarray, floors: np.ndarray,
                  link_radius: float, q: tuple[float, ...]) -> bool:
    """Is the motion q[:n] -> q[n:] valid, sampled as :meth:`Problem.motion_valid` samples it?

    Both ends and ``steps - 1`` interior points qa + (i / steps)(qb - qa), with
    steps = max(ceil(max_j |qb_j - qa_j| / resolution), 1). At each: joint bounds (with
    Problem.in_bounds's tolerance); static torques sum_{j >= i} k_j cos(phi_j)
    (:meth:`PlanarArm.static_torques`, accumulated in the same order) within tau_max; links
    clear of the obstacles (:func:`_links_clear`). ``circles`` (m, 3): x, y, radius;
    ``boxes`` (m, 4): x0, y0, x1, y1; ``floors`` (m,): heights; all m.
    """
    n = len(q) // 2
    dmax = 0.0
    for j in range(n):
        dmax = max(dmax, abs(q[n + j] - q[j]))
    steps = max(math.ceil(dmax / resolution), 1)
    terms = np.empty(n)
    phis = np.empty(n)
    xs = np.zeros(n + 1)
    ys = np.zeros(n + 1)
    obstacles = circles.shape[0] + boxes.shape[0] + floors.shape[0] > 0
    for s in range(steps + 1):
        t = s / steps
        phi = 0.0
        for j in range(n):
            x = q[n + j] if s == steps else q[j] + t * (q[n + j] - q[j])
            if not (x >= q_lo[j] - _BOUND_TOL and x <= q_hi[j] + _BOUND_TOL):
                return False
            phi += x
            phis[j] = phi
            terms[j] = k[j] * math.cos(phi)
        acc = 0.0
        for j in range(n - 1, -1, -1):
            acc += terms[j]
            if not (abs(acc) <= tau_max[j]):
                return False
        if obstacles:
            for j in range(n):  # PlanarArm.joint_positions
                xs[j + 1] = xs[j] + lengths[j] * math.cos(phis[j])
                ys[j + 1] = ys[j] + lengths[j] * math.sin(phis[j])
            if not _links_clear(xs, ys, circles, boxes, floors, link_radius):
                return False
    return True


if numba is not None:
    _point_segment_distance = _jit(_point_segment_distance)
    _point_box_sdf = _jit(_point_box_sdf)
    _segment_hits_box = _jit(_segment_hits_box)
    _links_clear = _jit(_links_clear)
    _motion_ok_nb = _jit(_motion_ok_py)


def _entry_point(dispatcher: Any, *arg_types: Any) -> Callable:
    """The compiled function for one signature, called without numba's per-call type dispatch.

    Calling the dispatcher costs about twice as much per call as its compiled entry point, and
    OMPL calls these hundreds of times per iteration.
    """
    try:
        return dispatcher.compile(tuple(arg_types))
    except Exception:  # pragma: no cover - fall back on the dispatcher
        return dispatcher


class _ProblemKernels:
    """Fast scalar checks and costs for one Problem, with constants taken from the Problem and its arm.

    ``motion_ok(qa + qb)`` and ``segment_cost(qa + qb)`` take the 2n floats of a motion as one
    tuple. ``compiled`` says whether numba compiled them. Obstacles other than Circle, Box
    and Floor (or a negative link radius) are checked by :meth:`Problem.collision_free` on
    the motion's points instead, which is correct but about 1000 times slower.
    """

    def __init__(self, problem: Problem, use_numba: bool = True) -> None:
        n = problem.n
        self.problem = problem
        self.n = n
        self.k = np.ascontiguousarray(problem.arm.gravity_coefficients(), dtype=float)
        self.tau_max = np.ascontiguousarray(problem.tau_max, dtype=float)
        self.q_lo = np.ascontiguousarray(problem.q_min, dtype=float)
        self.q_hi = np.ascontiguousarray(problem.q_max, dtype=float)
        self.lengths = np.ascontiguousarray(problem.arm.lengths, dtype=float)
        self.resolution = float(problem.motion_resolution_rad)
        if not (self.resolution > 0):
            raise PlannerError(f"problem.motion_resolution_rad must be > 0, got {self.resolution!r}")
        self.length_weight = float(problem.length_weight)
        P = _pair_weights(self.k, problem.torque_weight)  # as Problem.segment_static_cost_exact
        self.pair_weights = P
        self.link_radius = float(problem.link_radius_m)
        circles, boxes, floors, others = [], [], [], []
        for obstacle in problem.obstacles:
            kind = getattr(obstacle, "kind", None)
            if kind == "circle":
                circles.append([*obstacle.center_m, obstacle.radius_m])
            elif kind == "box":
                boxes.append([*obstacle.min_m, *obstacle.max_m])
            elif kind == "floor":
                floors.append(obstacle.height_m)
            else:
                others.append(obstacle)
        # obstacles the kernel cannot check go to Problem.collision_free
        self.slow_obstacles = bool(others) or (bool(problem.obstacles) and self.link_radius < 0)
        if self.slow_obstacles:
            circles, boxes, floors = [], [], []
        self.circles = np.array(circles, dtype=float).reshape(-1, 3)
        self.boxes = np.array(boxes, dtype=float).reshape(-1, 4)
        self.floors = np.array(floors, dtype=float).reshape(-1)
        self.compiled = bool(use_numba and numba is not None)
        if self.compiled:
            arr1, arr2 = numba.typeof(self.k), numba.typeof(self.boxes)
            tup = numba.types.UniTuple(numba.types.float64, 2 * n)
            f64 = numba.types.float64
            self._cost = _entry_point(_segment_cost_nb, numba.typeof(P), f64, tup)
            self._motion = _entry_point(_motion_ok_nb, arr1, arr1, arr1, arr1, f64, arr1, arr2, arr2, arr1, f64, tup)
        else:
            self._cost = _segment_cost_py
            self._motion = _motion_ok_py

    def segment_cost(self, q: tuple[float, ...]) -> float:
        """Exact static cost of the segment q[:n] -> q[n:], (N·m)^2·rad."""
        return self._cost(self.pair_weights, self.length_weight, q)

    def motion_ok(self, q: tuple[float, ...]) -> bool:
        """Is the motion q[:n] -> q[n:] valid (bounds, torques, obstacles)?"""
        ok = self._motion(self.k, self.tau_max, self.q_lo, self.q_hi, self.resolution, self.lengths,
                          self.circles, self.boxes, self.floors, self.link_radius, q)
        if ok and self.slow_obstacles:
            return bool(np.all(self.problem.collision_free(self.motion_points(q))))
        return bool(ok)

    def state_ok(self, q: tuple[float, ...]) -> bool:
        """Is the configuration q (n floats) valid?"""
        return self.motion_ok(tuple(q) + tuple(q))

    def motion_points(self, q: tuple[float, ...]) -> np.ndarray:
        """The configurations motion_ok checks along q[:n] -> q[n:], (steps + 1, n), as Problem.motion_valid."""
        n = self.n
        qa = np.asarray(q[:n], dtype=float)
        qb = np.asarray(q[n:], dtype=float)
        steps = max(math.ceil(float(np.max(np.abs(qb - qa))) / self.resolution), 1)
        t = np.arange(steps + 1) / steps
        pts = qa + t[:, None] * (qb - qa)
        pts[-1] = qb
        return pts

    def namespace(self) -> dict[str, Any]:
        """Names the generated callbacks use (see :func:`_generated`)."""
        if self.slow_obstacles:
            ok = self.motion_ok
        else:
            f, args = self._motion, (self.k, self.tau_max, self.q_lo, self.q_hi, self.resolution, self.lengths,
                                     self.circles, self.boxes, self.floors, self.link_radius)

            def ok(q: tuple[float, ...]) -> bool:
                return f(*args, q)

        return {"_Cost": ob.Cost, "_cost": self._cost, "_P": self.pair_weights, "_lw": self.length_weight,
                "_ok": ok, "_sqrt": math.sqrt, "_motion": self._motion, "_k": self.k, "_tm": self.tau_max,
                "_lo": self.q_lo, "_hi": self.q_hi, "_res": self.resolution, "_L": self.lengths,
                "_ci": self.circles, "_bx": self.boxes, "_fl": self.floors, "_r": self.link_radius}


def _generated(n: int, src: str, namespace: dict[str, Any], name: str) -> Callable:
    """Compile a small callback that reads OMPL states s1, s2 with constant indices, for this n.

    In ``src``, ``{s1}`` and ``{s2}`` become "s1[0], s1[1], ..., s1[n-1]" (and s2's), and
    ``{sqdist}`` the squared distance between the halves of a 2n-tuple ``x``. On
    ompl 2.0.1's states this is about twice as fast as ``s[0:n]`` or ``operator.itemgetter``,
    and one Python frame less per call than a generic method; OMPL calls these hundreds of
    times per iteration.
    """

    def items(s: str) -> str:
        return ", ".join(f"{s}[{i}]" for i in range(n))

    sqdist = " + ".join(f"(x[{i}] - x[{n + i}]) ** 2" for i in range(n))
    text = src.format(s1=items("s1"), s2=items("s2"), sqdist=sqdist)
    code = compile(text, f"<liftbench.ompl_planners.{name}>", "exec")
    exec(code, namespace)
    return namespace[name]


# ---------------------------------------------------------------- OMPL objects
#
# Each OMPL callback class is subclassed per problem (``type(...)``) with its hot method
# generated by _generated; an itertools.count counts the calls (cheaper than an attribute).

_CHECK_MOTION = """
def checkMotion(self, s1, s2, *_):
    _tick()
    return _motion(_k, _tm, _lo, _hi, _res, _L, _ci, _bx, _fl, _r, ({s1}, {s2}))
"""
_CHECK_MOTION_SLOW = """
def checkMotion(self, s1, s2, *_):
    _tick()
    return _ok(({s1}, {s2}))
"""
_CHECK_STATE = """
def check(s1):
    _tick()
    return _ok(({s1}, {s1}))
"""
_MOTION_COST = """
def motionCost(self, s1, s2):
    _tick()
    return _Cost(_cost(_P, _lw, ({s1}, {s2})))
"""
_MOTION_LENGTH = """
def motionCost(self, s1, s2):
    _tick()
    x = ({s1}, {s2})
    return _Cost(_sqrt({sqdist}))
"""


def _peek(counter: Any) -> int:
    """Current value of an itertools.count without advancing it (its repr is "count(N)")."""
    return int(repr(counter)[len("count("):-1])


def _subclass(base: type, name: str, kernels: _ProblemKernels, method: str, src: str) -> type:
    """``base`` with ``method`` generated from ``src`` for this problem, and a ``calls`` counter of it."""
    counter = itertools.count()
    ns = kernels.namespace() | {"_tick": counter.__next__}
    body = {
        method: _generated(kernels.n, src, ns, method),
        "calls": property(lambda self: _peek(counter), doc="number of calls of the generated method"),
        "__module__": __name__,
    }
    return type(name, (base,), body)  # nanobind types take a single base


def _motion_validator(si: ob.SpaceInformation, kernels: _ProblemKernels) -> ob.MotionValidator:
    """A MotionValidator sampling every motion as Problem.motion_valid does; one Python call per motion."""
    src = _CHECK_MOTION if not kernels.slow_obstacles else _CHECK_MOTION_SLOW
    return _subclass(ob.MotionValidator, "ProblemMotionValidator", kernels, "checkMotion", src)(si)


def _state_checker(kernels: _ProblemKernels) -> tuple[Callable[[ob.State], bool], Any]:
    """The per-state validity callable given to OMPL, and its call counter."""
    counter = itertools.count()
    ns = kernels.namespace() | {"_tick": counter.__next__}
    return _generated(kernels.n, _CHECK_STATE, ns, "check"), counter


class _StaticObjectiveBase(ob.OptimizationObjective):
    """The static torque objective; the per-problem subclass adds motionCost (exact segment integral)."""

    def __init__(self, si: ob.SpaceInformation, problem: Problem) -> None:
        super().__init__(si)
        self._problem = problem
        self.setCostThreshold(ob.Cost(0.0))  # never "good enough": use the whole budget (anytime)

    def stateCost(self, s: ob.State) -> ob.Cost:
        """The integrand c(q) = ||W tau_g(q)||^2 + length_weight, (N·m)^2 (rarely called)."""
        q = np.array([s[i] for i in range(self._problem.n)])
        return ob.Cost(float(self._problem.static_cost_rate(q)))


class _PythonLengthObjectiveBase(ob.OptimizationObjective):
    """Path length computed in Python: the same tree as ``length``, to price the callback alone."""

    def __init__(self, si: ob.SpaceInformation, problem: Problem) -> None:
        super().__init__(si)
        self.setCostThreshold(ob.Cost(0.0))

    def stateCost(self, s: ob.State) -> ob.Cost:
        return ob.Cost(1.0)


def _python_objective(si: ob.SpaceInformation, kernels: _ProblemKernels, objective: str) -> ob.OptimizationObjective:
    if objective == "static":
        cls = _subclass(_StaticObjectiveBase, "StaticTorqueObjective", kernels, "motionCost", _MOTION_COST)
    else:
        cls = _subclass(_PythonLengthObjectiveBase, "PythonLengthObjective", kernels, "motionCost", _MOTION_LENGTH)
    return cls(si, kernels.problem)


@contextlib.contextmanager
def ompl_log_level(verbose: bool) -> Iterator[None]:
    """OMPL's console at LOG_DEBUG when ``verbose``, else LOG_ERROR, restored on exit."""
    previous = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_DEBUG if verbose else ou.LOG_ERROR)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


def seed_ompl(seed: int) -> int:
    """Seed OMPL's global generator; every OMPL object created afterwards samples repeatably.

    OMPL rejects 0 and complains (at ERROR level) when reseeded after its first generator
    exists, although it does reseed; the complaint is silenced. Returns the seed given to OMPL.
    """
    ompl_seed = int(seed) % (2**32 - 1) + 1
    previous = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(ompl_seed)
    finally:
        ou.setLogLevel(previous)
    return ompl_seed


def _set_state(state: ob.State, q: np.ndarray) -> None:
    for i, v in enumerate(np.asarray(q, dtype=float)):
        state[i] = float(v)


def _path_waypoints(path: Any, n: int) -> np.ndarray:
    return np.array([[path.getState(i)[j] for j in range(n)] for i in range(path.getStateCount())], dtype=float)


# ---------------------------------------------------------------- planners


@dataclass(frozen=True)
class OmplOptions(PlannerOptions):
    """Options of every OMPL planner.

    Attributes:
        objective: "static" (the static torque objective, exact motion cost) or "length"
            (OMPL's path length, joint-space rad). Non-optimising planners (rrtconnect) use it
            only in the simplifier.
        range: longest edge the planner adds, rad (L2 in joint space); 0 = OMPL's default
            (0.2 x the diagonal of the joint box).
        goal_bias: probability of sampling the goal, in [0, 1]; None = the planner's default
            (0.05 for the RRT family).
        rewire_factor: scale of the RRT* / BIT* rewiring neighbourhood; None = OMPL's
            default (1.1). Fewer neighbours make iterations cheaper.
        k_nearest: RRT* family: rewire the k nearest neighbours (k = rewire_factor x
            2^(d+1) e (1 + 1/d) log n, OMPL's default) if true, or all neighbours within the
            r-disc radius if false; None = OMPL's default (true). The disc holds several times
            fewer neighbours in the lifting scenarios, hence fewer Python cost calls.
        simplify: run OMPL's PathSimplifier (with the objective) on the solution, for up to
            10 % of the time limit, taken from the planner's share.
        motion_check: "problem" (a Python motion validator sampling as Problem.motion_valid
            does, one call per motion) or "ompl" (OMPL's discrete motion validator calling a
            Python state checker per state).
        accept_approximate: return OMPL's approximate solution (it stops short of the goal)
            as status "approximate" instead of "timeout".
    """

    objective: str = "static"
    range: float = 0.0
    goal_bias: float | None = None
    rewire_factor: float | None = None
    k_nearest: bool | None = None
    simplify: bool = False
    motion_check: str = "problem"
    accept_approximate: bool = False

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if self.motion_check not in MOTION_CHECKS:
            raise ValueError(f"motion_check must be one of {', '.join(MOTION_CHECKS)}, got {self.motion_check!r}")
        if not (isinstance(self.range, int | float) and self.range >= 0):
            raise ValueError(f"range must be a number of radians >= 0, got {self.range!r}")
        if self.goal_bias is not None and not (0.0 <= self.goal_bias <= 1.0):
            raise ValueError(f"goal_bias must be in [0, 1], got {self.goal_bias!r}")
        if self.rewire_factor is not None and not (self.rewire_factor > 0):
            raise ValueError(f"rewire_factor must be > 0, got {self.rewire_factor!r}")
        if self.k_nearest is not None and not isinstance(self.k_nearest, bool):
            raise ValueError(f"k_nearest must be true, false or null, got {self.k_nearest!r}")
        for name in ("simplify", "accept_approximate"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class OmplPlannerSpec:
    """One row of the name -> OMPL planner table.

    Attributes:
        ompl_class: class name in ``ompl.geometric``.
        summary: one line for ``liftbench list``.
        anytime: keeps improving its solution until the time is up.
        planner_data: ``getPlannerData`` is safe to call (for the vertex count). BIT*'s
            leaks the SpaceInformation in ompl 2.0.1 (nanobind then reports it at exit).
    """

    ompl_class: str
    summary: str
    anytime: bool = True
    planner_data: bool = True


OMPL_PLANNERS: dict[str, OmplPlannerSpec] = {
    "rrtstar": OmplPlannerSpec("RRTstar", "OMPL RRT*: asymptotically optimal RRT, anytime"),
    "informed_rrtstar": OmplPlannerSpec(
        "InformedRRTstar",
        "OMPL Informed RRT*: RRT* sampling only where a better path can lie (no heuristic for the "
        "static objective, whose lower bound is 0)",
    ),
    "rrtconnect": OmplPlannerSpec("RRTConnect", "OMPL RRT-Connect: bidirectional RRT, first solution", anytime=False),
    "bitstar": OmplPlannerSpec("BITstar", "OMPL BIT*: batch informed trees, anytime", planner_data=False),
    "sorrtstar": OmplPlannerSpec("SORRTstar", "OMPL SORRT*: sorted informed RRT*, anytime"),
    "rrt": OmplPlannerSpec("RRT", "OMPL RRT: first solution, not optimising", anytime=False),
}


# option -> the OMPL planner's setter; an option the planner has no setter for is rejected
_SETTERS = (("range", "setRange"), ("goal_bias", "setGoalBias"), ("rewire_factor", "setRewireFactor"),
            ("k_nearest", "setKNearest"))


def _given(options: OmplOptions, name: str) -> bool:
    """Was the option set away from "the planner's default" (None; 0 for range)?"""
    value = getattr(options, name)
    return value is not None and not (name == "range" and value == 0)


class OmplPlanner(Planner):
    """Base of the OMPL adapters; subclasses set ``name`` and ``ompl_class``."""

    Options = OmplOptions
    ompl_class: ClassVar[str] = ""
    spec: ClassVar[OmplPlannerSpec]
    stochastic = True
    supports_max_iterations = True  # the termination condition stops at Budget.max_iterations

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        cls = getattr(og, self.ompl_class, None)
        if cls is None:
            raise PlannerError(f"planner {self.name!r}: ompl.geometric has no {self.ompl_class}")
        self._ompl_cls = cls
        for opt, setter in _SETTERS:
            if _given(self.options, opt) and not hasattr(cls, setter):
                raise PlannerOptionError(f"planner {self.name!r} ({self.ompl_class}) has no option {opt!r}")

    def solve(self, problem: Problem, budget: Budget) -> Plan:
        return _solve(self, problem, budget, self.options.objective)


@dataclass
class _Run:
    """Bookkeeping of one OMPL solve."""

    t0: float = 0.0
    deadline: float = 0.0
    max_iterations: int | None = None
    ptc_calls: int = 0
    best: float = math.inf
    progress: list[tuple[float, float]] = field(default_factory=list)
    stop_reason: str = "planner"


def _solve(planner: OmplPlanner, problem: Problem, budget: Budget, objective: str) -> Plan:
    """Set OMPL up for ``problem``, solve within ``budget``, translate the result; frees every OMPL object.

    An exception (a bug, or Ctrl-C inside a callback) propagates with its traceback, but the
    local variables of the frames it passed through are cleared, so that no OMPL object is
    kept alive by it until interpreter exit (nanobind would report them as leaked).
    """
    try:
        return _solve_inner(planner, problem, budget, objective)
    except BaseException as exc:
        traceback.clear_frames(exc.__traceback__)
        raise


def _solve_inner(planner: OmplPlanner, problem: Problem, budget: Budget, objective: str) -> Plan:
    opts: OmplOptions = planner.options  # type: ignore[assignment]
    t_setup = time.perf_counter()
    n = problem.n
    kernels = _ProblemKernels(problem)
    state_checker, state_checks = _state_checker(kernels)
    with ompl_log_level(budget.verbose):
        ompl_seed = seed_ompl(budget.seed)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(problem.q_min[i]))
            bounds.setHigh(i, float(problem.q_max[i]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(state_checker)
        # L2 steps of at most the problem's resolution, so that inf-norm steps are too
        si.setStateValidityCheckingResolution(kernels.resolution / space.getMaximumExtent())
        validator = None
        if opts.motion_check == "problem":
            validator = _motion_validator(si, kernels)
            si.setMotionValidator(validator)
        si.setup()
        start, goal = si.allocState(), si.allocState()
        _set_state(start, problem.start)
        _set_state(goal, problem.goal)
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal)
        if objective == "length":
            obj = ob.PathLengthOptimizationObjective(si)
            obj.setCostThreshold(ob.Cost(0.0))
        elif objective in ("static", "python_length"):
            obj = _python_objective(si, kernels, objective)
        else:  # pragma: no cover - options are validated
            raise PlannerOptionError(f"unknown objective {objective!r}")
        pdef.setOptimizationObjective(obj)
        pl = planner._ompl_cls(si)
        for opt, setter in _SETTERS:
            if _given(opts, opt):
                getattr(pl, setter)(getattr(opts, opt))
        pl.setProblemDefinition(pdef)
        pl.setup()
        try:
            return _run(planner, problem, budget, opts, kernels, si, pdef, pl, obj, validator, state_checks,
                        t_setup, ompl_seed, objective)
        finally:
            pl.clear()
            pdef.clearSolutionPaths()


def _run(planner: OmplPlanner, problem: Problem, budget: Budget, opts: OmplOptions, kernels: _ProblemKernels,
         si: Any, pdef: Any, pl: Any, obj: Any, validator: Any, state_checks: Any, t_setup: float,
         ompl_seed: int, objective: str) -> Plan:
    """Solve under a Python termination condition and translate OMPL's answer into a Plan.

    The termination condition stops at ``budget.time_limit_s`` after the start of OMPL's
    solve (set-up, e.g. loading the compiled kernels, is not counted against it; it is in
    ``stats["setup_time_s"]``) or at ``budget.max_iterations`` (the planner's own iteration
    count, or termination-condition evaluations for planners without one, e.g. RRT-Connect).
    Progress times are seconds since the start of OMPL's solve.
    """
    n = problem.n
    simplify_share = 0.1 if opts.simplify else 0.0
    run = _Run(max_iterations=budget.max_iterations)
    num_iterations = getattr(pl, "numIterations", None)
    best_cost = getattr(pl, "bestCost", None)

    def terminate() -> bool:
        now = time.perf_counter()
        run.ptc_calls += 1
        if best_cost is not None:
            c = best_cost().value()
            if c < run.best:
                run.best = c
                run.progress.append((now - run.t0, c))
        if now >= run.deadline:
            run.stop_reason = "time"
            return True
        if run.max_iterations is not None:
            done = num_iterations() if num_iterations is not None else run.ptc_calls
            if done >= run.max_iterations:
                run.stop_reason = "iterations"
                return True
        return False

    setup_time = time.perf_counter() - t_setup
    run.t0 = time.perf_counter()
    run.deadline = run.t0 + budget.time_limit_s * (1.0 - simplify_share)
    status = pl.solve(ob.PlannerTerminationCondition(terminate))
    solve_time = time.perf_counter() - run.t0
    st = status.getStatus()
    T = ob.PlannerStatus
    if best_cost is None and st == T.EXACT_SOLUTION and pdef.hasExactSolution():
        c = pdef.getSolutionPath().cost(pdef.getOptimizationObjective()).value()
        run.progress.append((solve_time, c))
    iterations = int(num_iterations()) if num_iterations is not None else run.ptc_calls
    vertices = None
    if planner.spec.planner_data:
        data = ob.PlannerData(si)
        pl.getPlannerData(data)
        vertices = int(data.numVertices())
        del data
    stats: dict[str, Any] = {
        "ompl_status": status.asString(),
        "ompl_planner": planner.ompl_class,
        "objective": objective,
        "iterations": iterations,
        "vertices": vertices,
        "ompl_solve_time_s": solve_time,
        "setup_time_s": setup_time,
        "stop_reason": run.stop_reason,
        "seed": budget.seed,
        "ompl_seed": ompl_seed,
        "motion_checks": validator.calls if validator is not None else None,
        "state_checks": _peek(state_checks),
        "motion_cost_calls": getattr(obj, "calls", None),
        "compiled_kernels": kernels.compiled,
    }
    if best_cost is not None and math.isfinite(run.best):
        stats["ompl_best_cost"] = run.best
    plan = Plan(status=PlanStatus.FAILED, progress=run.progress, stats=stats)
    budget_words = (f"{budget.time_limit_s:g} s" if run.stop_reason != "iterations"
                    else f"{budget.max_iterations} iterations")

    if st == T.EXACT_SOLUTION and pdef.hasExactSolution():
        plan.waypoints = _path_waypoints(pdef.getSolutionPath(), n)
        plan.status = PlanStatus.EXACT
        if opts.simplify:
            plan.waypoints = _simplified(problem, si, pdef, plan.waypoints, objective,
                                         max(budget.time_limit_s * simplify_share, 1e-3), stats)
    elif st == T.APPROXIMATE_SOLUTION and pdef.hasSolution():
        partial = _path_waypoints(pdef.getSolutionPath(), n)
        gap = float(pdef.getSolutionDifference())
        stats["approximate_goal_distance_rad"] = gap
        stats["approximate_waypoints"] = partial
        words = (f"no valid path reached the goal within {budget_words} ({iterations} iterations, "
                 f"{stats['vertices']} vertices); OMPL's approximate solution ends {gap:.4g} rad from the goal")
        if opts.accept_approximate:
            plan.status, plan.waypoints, plan.message = PlanStatus.APPROXIMATE, partial, words
        else:
            plan.status, plan.message = PlanStatus.TIMEOUT, words
    elif st == T.TIMEOUT or (st == T.APPROXIMATE_SOLUTION and not pdef.hasSolution()):
        plan.status = PlanStatus.TIMEOUT
        plan.message = (f"no valid path reached the goal within {budget_words} ({iterations} iterations, "
                        f"{stats['vertices']} vertices)")
    elif st == T.INVALID_START:
        plan.status = PlanStatus.INVALID_START
        plan.message = f"OMPL rejected the start: {problem.invalid_reason(problem.start) or status.asString()}"
    elif st == T.INVALID_GOAL:
        plan.status = PlanStatus.INVALID_GOAL
        plan.message = f"OMPL rejected the goal: {problem.invalid_reason(problem.goal) or status.asString()}"
    else:
        plan.status = PlanStatus.FAILED
        plan.message = f"OMPL returned status {status.asString()!r}"

    if plan.waypoints is not None:
        plan.cost = problem.path_static_cost(plan.waypoints)
        stats["path_length_rad"] = float(np.sum(np.linalg.norm(np.diff(plan.waypoints, axis=0), axis=1)))
    return plan


def _simplified(problem: Problem, si: Any, pdef: Any, waypoints: np.ndarray, objective: str, seconds: float,
                stats: dict[str, Any]) -> np.ndarray:
    """OMPL's PathSimplifier on the solution, kept only if it does not worsen the objective.

    ompl 2.0.1's simplifier first tries the straight start-goal motion and removes vertices
    whenever the shortcut is valid, whatever the objective says (measured: it turned an RRT*
    path of static cost 7.8e3 into the straight line, 1.66e4), so the result is compared with
    the original under the planner's objective (the static ruler, or length).
    """
    t0 = time.perf_counter()
    path = og.PathGeometric(pdef.getSolutionPath())
    simplifier = og.PathSimplifier(si, pdef.getGoal(), pdef.getOptimizationObjective())
    simplifier.simplify(path, seconds)
    out = _path_waypoints(path, problem.n)
    del simplifier, path

    def measure(w: np.ndarray) -> float:
        if objective == "length":
            return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))
        return problem.path_static_cost(w)

    before, after = measure(waypoints), measure(out)
    stats["simplify_time_s"] = time.perf_counter() - t0
    stats["simplify_objective_before"] = before
    stats["simplify_objective_after"] = after
    stats["simplify_kept"] = bool(after <= before)
    return out if after <= before else waypoints


def register_ompl_planner(name: str, spec: OmplPlannerSpec) -> type[OmplPlanner] | None:
    """Add an ``ompl.geometric`` planner to the registry under ``name``; None if the bindings lack it."""
    if getattr(og, spec.ompl_class, None) is None:
        return None
    OMPL_PLANNERS[name] = spec
    cls = type(
        f"Ompl{spec.ompl_class}Planner",
        (OmplPlanner,),
        {"__doc__": spec.summary, "name": name, "ompl_class": spec.ompl_class, "spec": spec,
         "anytime": spec.anytime, "__module__": __name__},
    )
    register_planner(cls)
    return cls


for _name, _spec in list(OMPL_PLANNERS.items()):
    if register_ompl_planner(_name, _spec) is None:
        del OMPL_PLANNERS[_name]


# ---------------------------------------------------------------- measurement


def rrt_iteration_rates(problem: Problem, seconds: float = 2.0, seed: int = 0, planner: str = "rrtstar",
                        **options: Any) -> dict[str, Any]:
    """The price of the Python objective: RRT* iterations per second with each objective.

    Runs ``planner`` for ``seconds`` (wall clock) with, in turn, the built-in path-length
    objective (``length``, C++ only), path length computed by a Python callback
    (``python_length``: the same tree as ``length``, so the difference is the callback's
    dispatch alone) and the static torque objective (``static``). Validity checking is the
    same in all three.

    Returns:
        {"length": {...}, "python_length": {...}, "static": {...}, "ratio_static_to_length": float,
        "ratio_python_length_to_length": float}; each entry has iterations, iterations_per_s,
        vertices, motion_cost_calls, calls_per_iteration, motion_checks, best_cost, status.
    """
    from planners.base import planner_class

    cls = planner_class(planner)
    if not issubclass(cls, OmplPlanner):
        raise PlannerError(f"{planner!r} is not an OMPL planner")
    out: dict[str, Any] = {"problem": problem.name, "planner": planner, "seconds": seconds, "seed": seed}
    for objective in ("length", "python_length", "static"):
        p = cls(**options)
        plan = _solve(p, problem, Budget(time_limit_s=seconds, seed=seed), objective)
        s = plan.stats
        its = s["iterations"]
        calls = s["motion_cost_calls"]
        out[objective] = {
            "iterations": its,
            "iterations_per_s": its / s["ompl_solve_time_s"],
            "vertices": s["vertices"],
            "motion_cost_calls": calls,
            "calls_per_iteration": None if calls is None else calls / max(its, 1),
            "motion_checks": s["motion_checks"],
            "best_cost": s.get("ompl_best_cost"),
            "static_cost": plan.cost,
            "status": plan.status.value,
        }
    out["ratio_static_to_length"] = out["static"]["iterations_per_s"] / out["length"]["iterations_per_s"]
    out["ratio_python_length_to_length"] = (
        out["python_length"]["iterations_per_s"] / out["length"]["iterations_per_s"])
    return out


def motion_cost_call_times(problem: Problem, count: int = 20000, seed: int = 0) -> dict[str, float]:
    """Microseconds per ``motionCost`` call, as OMPL's C++ makes them, for each way of computing it.

    OMPL's ``PathGeometric.cost`` calls the objective's motionCost once per segment of a
    path of ``count`` random states. Entries: ``length`` (C++ path length: the loop alone),
    ``python_constant`` (a Python override returning a ready Cost: the price of crossing into
    Python), ``python_new_cost`` (the same, building a new Cost), ``python_length`` (reading
    the two states and computing the length in Python), ``static`` (the static torque
    objective: reading the states, the compiled closed form, a new Cost).
    """
    kernels = _ProblemKernels(problem)
    rng = np.random.default_rng(seed)
    ready = ob.Cost(1.0)

    class _Ready(ob.OptimizationObjective):
        def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:
            return ready

    class _New(ob.OptimizationObjective):
        def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:
            return ob.Cost(1.0)

    def run() -> dict[str, float]:
        space = ob.RealVectorStateSpace(problem.n)
        space.setBounds(-10.0, 10.0)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(lambda s: True)
        si.setup()
        path = og.PathGeometric(si)
        for q in rng.uniform(problem.q_min, problem.q_max, (count, problem.n)):
            s = si.allocState()
            _set_state(s, q)
            path.append(s)  # copies; the Python wrapper frees s (never si.freeState it)
        objectives = {
            "length": ob.PathLengthOptimizationObjective(si),
            "python_constant": _Ready(si),
            "python_new_cost": _New(si),
            "python_length": _python_objective(si, kernels, "python_length"),
            "static": _python_objective(si, kernels, "static"),
        }
        out = {}
        for name, obj in objectives.items():
            t0 = time.perf_counter()
            path.cost(obj)
            out[name] = (time.perf_counter() - t0) / (count - 1) * 1e6
        return out

    return run()


def warmup() -> float:
    """Compile the numba kernels this module uses for 2- and 3-link arms (all obstacle kinds);
    returns seconds. The runner calls it once per worker, so that JIT time is not charged to a
    run's planning time; with numba's on-disk cache it is fast after the first time."""
    from dynamics.arm import PlanarArm
    from planners.problem.obstacles import Box, Circle, Floor

    t0 = time.perf_counter()
    for n in (2, 3):
        arm = PlanarArm([0.5] * n, [1.0] * n, 1.0)
        problem = Problem(arm, q_min=-np.ones(n), q_max=np.ones(n), tau_max=np.full(n, 100.0),
                          start=np.zeros(n), goal=np.full(n, 0.1),
                          obstacles=(Circle((5.0, 5.0), 0.1), Box((4.0, 4.0), (4.5, 4.5)), Floor(-5.0)))
        kernels = _ProblemKernels(problem)
        q = (0.0,) * n + (0.1,) * n
        kernels.segment_cost(q)
        kernels.motion_ok(q)
        problem.segment_static_cost_exact(problem.start, problem.goal)
    return time.perf_counter() - t0

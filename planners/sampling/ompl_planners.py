"""OMPL's sampling-based planners (RRT*, RRT-Connect, Informed RRT*, ...) behind the liftbench interface.

Every planner in :data:`OMPL_PLANNERS` plans in the n-D joint box (an OMPL
``RealVectorStateSpace`` with bounds ``problem.q_min .. problem.q_max``) through the same
adapter, :class:`OmplPlanner`:

- **Validity** is the problem's, the same compiled code as ``Problem.is_valid`` and
  ``Problem.motion_valid`` (:mod:`planners.sampling.ompl_callbacks`): a state checker, and a
  Python ``MotionValidator`` calling the certified motion check of
  :mod:`planners.problem.motion` once per motion (no sampling: a motion is accepted only when
  a conservative bound proves the whole segment valid). ``motion_check="ompl"`` uses OMPL's own
  discrete motion validator instead, which samples states at a resolution set with
  ``setStateValidityCheckingResolution``; a path found that way is certified afterwards and
  reported ``failed`` (with the reason) when the certified check rejects it.
- **Objective** ``static`` is the static torque objective of the lattice planners,
  integral of ||W tau_g(q)||^2 + length_weight over joint-space arc length, as a Python
  subclass of ``OptimizationObjective`` overriding ``motionCost`` with the exact closed form
  of :meth:`Problem.segment_static_cost_exact` (:mod:`planners.sampling.ompl_callbacks`).
  ``length`` is OMPL's built-in ``PathLengthOptimizationObjective`` (no Python in the loop).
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
time budget. :func:`register_ompl_planner` adds others. Measurements (iteration rates, callback
costs) are in :mod:`planners.sampling.ompl_measure`.
"""

from __future__ import annotations

import contextlib
import math
import time
import traceback
from collections.abc import Iterator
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
from planners.sampling.ompl_callbacks import (
    ProblemKernels,
    motion_validator,
    peek,
    python_objective,
    state_checker,
)

_ProblemKernels = ProblemKernels  # the name earlier code and tests use

OBJECTIVES = ("static", "length")
MOTION_CHECKS = ("problem", "ompl")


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
        motion_check: "problem" (a Python motion validator calling the problem's certified
            motion check, one call per motion) or "ompl" (OMPL's discrete motion validator
            sampling a Python state checker; the path is certified afterwards, a rejected one
            is ``failed``).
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


def _solve(planner: OmplPlanner, problem: Problem, budget: Budget, objective: str,
           reference_check: bool = False) -> Plan:
    """Set OMPL up for ``problem``, solve within ``budget``, translate the result; frees every OMPL object.

    ``reference_check``: the motion validator uses the old sampled check
    (:func:`planners.problem.motion.sampled_motion_tuple_reference`) instead of the certified
    one; only for ``liftbench perf``'s comparison (the plan's status is then certified
    afterwards like any other).

    An exception (a bug, or Ctrl-C inside a callback) propagates with its traceback, but the
    local variables of the frames it passed through are cleared, so that no OMPL object is
    kept alive by it until interpreter exit (nanobind would report them as leaked).
    """
    try:
        return _solve_inner(planner, problem, budget, objective, reference_check)
    except BaseException as exc:
        traceback.clear_frames(exc.__traceback__)
        raise


def _solve_inner(planner: OmplPlanner, problem: Problem, budget: Budget, objective: str,
                 reference_check: bool) -> Plan:
    opts: OmplOptions = planner.options  # type: ignore[assignment]
    t_setup = time.perf_counter()
    n = problem.n
    kernels = ProblemKernels(problem, motion_check="sampled_reference" if reference_check else "certified")
    checker, state_checks = state_checker(kernels)
    with ompl_log_level(budget.verbose):
        ompl_seed = seed_ompl(budget.seed)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(problem.q_min[i]))
            bounds.setHigh(i, float(problem.q_max[i]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(checker)
        # L2 steps of at most the problem's resolution, so that inf-norm steps are too
        si.setStateValidityCheckingResolution(kernels.resolution / space.getMaximumExtent())
        validator = None
        if opts.motion_check == "problem":
            validator = motion_validator(si, kernels)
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
            obj = python_objective(si, kernels, objective)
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


def _run(planner: OmplPlanner, problem: Problem, budget: Budget, opts: OmplOptions, kernels: ProblemKernels,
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
        "state_checks": peek(state_checks),
        "motion_cost_calls": getattr(obj, "calls", None),
        "compiled_kernels": kernels.compiled,
        "motion_check": kernels.motion_check,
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

    if plan.waypoints is not None and not problem.path_valid(plan.waypoints):
        # OMPL's own sampled validator (motion_check="ompl") can accept a corner cut
        reason = problem.path_invalid_reason(plan.waypoints)
        stats["uncertified_waypoints"] = plan.waypoints
        plan.status, plan.waypoints = PlanStatus.FAILED, None
        plan.message = f"the path OMPL found is not certified valid: {reason}"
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


def warmup() -> float:
    """Compile the numba kernels this module uses for 2- and 3-link arms (all obstacle kinds, both
    motion checks);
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
        for check in ("certified", "sampled_reference"):
            kernels = ProblemKernels(problem, motion_check=check)
            q = (0.0,) * n + (0.1,) * n
            kernels.segment_cost(q)
            kernels.motion_ok(q)
            kernels.state_ok(q[:n])
        problem.motion_valid(problem.start, problem.goal)
        problem.segment_static_cost_exact(problem.start, problem.goal)
    return time.perf_counter() - t0

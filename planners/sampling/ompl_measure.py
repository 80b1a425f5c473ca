"""Measurements of the OMPL adapter: iteration rates per objective and per motion check, callback costs.

Used by ``liftbench perf rrt`` (:mod:`benchmarks.perf.rrt`); nothing here plans for a user.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import ompl.base as ob
import ompl.geometric as og

from planners.base import Budget, PlannerError, planner_class
from planners.problem import Problem
from planners.sampling.ompl_callbacks import ProblemKernels, python_objective
from planners.sampling.ompl_planners import OmplPlanner, _set_state, _solve


def _rates(plan: Any) -> dict[str, Any]:
    s = plan.stats
    its = s["iterations"]
    calls = s["motion_cost_calls"]
    return {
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


def _ompl_class(planner: str) -> type[OmplPlanner]:
    cls = planner_class(planner)
    if not issubclass(cls, OmplPlanner):
        raise PlannerError(f"{planner!r} is not an OMPL planner")
    return cls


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
    cls = _ompl_class(planner)
    out: dict[str, Any] = {"problem": problem.name, "planner": planner, "seconds": seconds, "seed": seed}
    for objective in ("length", "python_length", "static"):
        plan = _solve(cls(**options), problem, Budget(time_limit_s=seconds, seed=seed), objective)
        out[objective] = _rates(plan)
    out["ratio_static_to_length"] = out["static"]["iterations_per_s"] / out["length"]["iterations_per_s"]
    out["ratio_python_length_to_length"] = (
        out["python_length"]["iterations_per_s"] / out["length"]["iterations_per_s"])
    return out


def motion_check_rates(problem: Problem, seconds: float = 2.0, seed: int = 0, planner: str = "rrtstar",
                       **options: Any) -> dict[str, Any]:
    """RRT* iterations per second with the certified motion check against the old sampled one.

    Runs ``planner`` (static objective) for ``seconds`` each with the certified check and with
    the old 1-degree sampled check (:func:`planners.problem.motion.sampled_motion_tuple_reference`,
    compiled alike, a reference only), in the same process, alternating.

    Returns:
        {"certified": {...}, "sampled_reference": {...}, "ratio_certified_to_sampled": float}.
    """
    cls = _ompl_class(planner)
    out: dict[str, Any] = {"problem": problem.name, "planner": planner, "seconds": seconds, "seed": seed}
    for name, ref in (("sampled_reference", True), ("certified", False)):
        plan = _solve(cls(**options), problem, Budget(time_limit_s=seconds, seed=seed), "static",
                      reference_check=ref)
        out[name] = _rates(plan)
    out["ratio_certified_to_sampled"] = (out["certified"]["iterations_per_s"]
                                         / out["sampled_reference"]["iterations_per_s"])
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
    kernels = ProblemKernels(problem)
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
            "python_length": python_objective(si, kernels, "python_length"),
            "static": python_objective(si, kernels, "static"),
        }
        out = {}
        for name, obj in objectives.items():
            t0 = time.perf_counter()
            path.cost(obj)
            out[name] = (time.perf_counter() - t0) / (count - 1) * 1e6
        return out

    return run()

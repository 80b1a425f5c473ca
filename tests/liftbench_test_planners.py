"""Test-only planners, registered as a liftbench plugin (``LIFTBENCH_PLUGINS=liftbench_test_planners``).

They let the runner's tests exercise every outcome without depending on the real planners:
a straight line, a seeded random detour with anytime progress, a planner that claims an exact
solution for a path through an obstacle, and planners that raise, abort (SIGABRT, like a
segfault in a C extension), hang, sleep, or exhaust memory.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from planners.base import Plan, Planner, PlannerOptions, PlanStatus, register_planner


@dataclass(frozen=True)
class StraightOptions(PlannerOptions):
    n_points: int = 5
    sleep_s: float = 0.0

    def __post_init__(self) -> None:
        if self.n_points < 2:
            raise ValueError(f"n_points must be >= 2, got {self.n_points}")


@register_planner
class StraightPlanner(Planner):
    """The straight joint-space segment from start to goal (deterministic)."""

    name = "test_straight"
    Options = StraightOptions

    def solve(self, problem, budget):
        if self.options.sleep_s:
            time.sleep(self.options.sleep_s)
        wp = np.linspace(problem.start, problem.goal, self.options.n_points)
        return Plan(PlanStatus.EXACT, waypoints=wp, cost=float(problem.path_static_cost(wp)),
                    stats={"iterations": self.options.n_points, "note": "straight"})


@dataclass(frozen=True)
class DetourOptions(PlannerOptions):
    amplitude_deg: float = 10.0


@register_planner
class DetourPlanner(Planner):
    """Start -> a seeded random midpoint -> goal, with a fake anytime progress list (stochastic)."""

    name = "test_detour"
    Options = DetourOptions
    stochastic = True
    anytime = True

    def solve(self, problem, budget):
        rng = np.random.default_rng(budget.seed)
        mid = 0.5 * (problem.start + problem.goal)
        mid = mid + np.deg2rad(self.options.amplitude_deg) * rng.uniform(-1, 1, problem.n)
        wp = np.vstack([problem.start, mid, problem.goal])
        cost = float(problem.path_static_cost(wp))
        return Plan(PlanStatus.EXACT, waypoints=wp, cost=cost, stats={"iterations": 3},
                    progress=[(0.001, 2 * cost), (0.002, cost)])


@register_planner
class RaisingPlanner(Planner):
    """Raises RuntimeError."""

    name = "test_raise"

    def solve(self, problem, budget):
        raise RuntimeError("test planner failure on purpose")


@register_planner
class AbortingPlanner(Planner):
    """Kills its own process with SIGABRT, as a crashing C extension would."""

    name = "test_abort"

    def solve(self, problem, budget):
        os.abort()


@register_planner
class HangingPlanner(Planner):
    """Never returns (ignores its budget)."""

    name = "test_hang"

    def solve(self, problem, budget):
        while True:
            time.sleep(0.05)


@dataclass(frozen=True)
class MemoryOptions(PlannerOptions):
    gigabytes: float = 64.0


@register_planner
class MemoryHogPlanner(Planner):
    """Allocates far more memory than any limit allows."""

    name = "test_memory"
    Options = MemoryOptions

    def solve(self, problem, budget):
        big = np.ones(int(self.options.gigabytes * 2**30 // 8))
        return Plan(PlanStatus.EXACT, waypoints=np.vstack([problem.start, problem.goal]), cost=float(big[0]))



@register_planner
class CollidingPlanner(Planner):
    """Claims ``exact`` for a path whose middle waypoint sits inside the first obstacle (garbage)."""

    name = "test_colliding"

    def solve(self, problem, budget):
        ob = problem.obstacles[0]
        target = np.mean([ob.min_m, ob.max_m], axis=0)  # a box's centre
        # a configuration whose tip is at the target: reach it with the first two links, third folded back
        rng = np.random.default_rng(0)
        q = rng.uniform(problem.q_min, problem.q_max, (20000, problem.n))
        tips = problem.arm.tip(q)
        mid = q[int(np.argmin(np.linalg.norm(tips - target, axis=1)))]
        wp = np.vstack([problem.start, mid, problem.goal])
        return Plan(PlanStatus.EXACT, waypoints=wp, cost=float(problem.path_static_cost(wp)))

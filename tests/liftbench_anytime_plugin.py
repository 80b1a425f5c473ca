"""Test-only anytime planner, loaded as a liftbench plugin by the tiny run of ``liftbench_tiny_run``.

Planner Arena's Progress tab smooths progress with loess, which needs several distinct cost
levels per run; ``test_anytime`` improves its path a few times over a few tenths of a second, as
an anytime planner does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planners.base import Plan, Planner, PlannerOptions, PlanStatus, register_planner


@dataclass(frozen=True)
class AnytimeOptions(PlannerOptions):
    duration_s: float = 0.3
    improvements: int = 8


@register_planner
class AnytimePlanner(Planner):
    """Start -> seeded midpoints shrinking towards the straight line, one improvement at a time (anytime)."""

    name = "test_anytime"
    Options = AnytimeOptions
    stochastic = True
    anytime = True

    def solve(self, problem, budget):
        rng = np.random.default_rng(budget.seed)
        t0 = time.perf_counter()
        mid0 = 0.5 * (problem.start + problem.goal)
        offset = np.deg2rad(30.0) * rng.uniform(-1, 1, problem.n)
        progress, wp, best = [], None, np.inf
        k = self.options.improvements
        for i in range(k):
            time.sleep(self.options.duration_s / k * rng.uniform(0.5, 1.5))
            cand = np.vstack([problem.start, mid0 + offset * (1 - i / k), problem.goal])
            cost = float(problem.path_static_cost(cand))
            if cost < best:
                best, wp = cost, cand
            progress.append((time.perf_counter() - t0, best))
        return Plan(PlanStatus.EXACT, waypoints=wp, cost=best, stats={"iterations": k}, progress=progress)

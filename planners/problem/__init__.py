"""The planning problem and its checks: the arm with its limits, the obstacles, the static objective.

``definition`` holds :class:`Problem` (re-exported here: ``from planners.problem import Problem``),
``obstacles`` the circle, box and floor with their signed distances, ``static_cost`` the exact
closed-form segment integral of the static objective.
"""

from planners.problem.definition import DEFAULT_COST_STEP_RAD, DEFAULT_MOTION_RESOLUTION_RAD, Problem

__all__ = ["DEFAULT_COST_STEP_RAD", "DEFAULT_MOTION_RESOLUTION_RAD", "Problem"]

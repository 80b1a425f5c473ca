"""Planning problems, the planner interface and every planner."""

from planners.base import (
    Budget,
    Plan,
    Planner,
    PlannerError,
    PlannerOptionError,
    PlannerOptions,
    PlanStatus,
    UnknownPlannerError,
    available_planners,
    get_planner,
    planner_info,
    register_planner,
)
from planners.problem import Problem

__all__ = [
    "Budget",
    "Plan",
    "PlanStatus",
    "Planner",
    "PlannerError",
    "PlannerOptionError",
    "PlannerOptions",
    "Problem",
    "UnknownPlannerError",
    "available_planners",
    "get_planner",
    "planner_info",
    "register_planner",
]

"""The records of a planning call: the budget that goes in, the plan (with its status) that comes out,
and the planner errors. Plain dataclasses; nothing here plans."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import Any

import numpy as np

from dynamics.trajectory import Trajectory


class PlannerError(Exception):
    """Base of liftbench's planner errors (bad names, bad options)."""


class UnknownPlannerError(PlannerError, KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class PlannerOptionError(PlannerError, ValueError):
    pass


class PlanStatus(StrEnum):
    """Outcome of a planning call (string values, as written to tables)."""

    EXACT = "exact"
    APPROXIMATE = "approximate"
    FAILED = "failed"
    TIMEOUT = "timeout"
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"

    @property
    def solved(self) -> bool:
        return self in (PlanStatus.EXACT, PlanStatus.APPROXIMATE)


@dataclass(frozen=True)
class Budget:
    """What a planning call may spend.

    Attributes:
        time_limit_s: wall-clock seconds for the solve.
        seed: seed of the planner's random generator (stochastic planners).
        max_iterations: optional cap on iterations / expansions, planner-defined.
        verbose: let the backend print its own log (OMPL, Ipopt).
    """

    time_limit_s: float = 30.0
    seed: int = 0
    max_iterations: int | None = None
    verbose: bool = False

    def __post_init__(self) -> None:
        if not (self.time_limit_s > 0):
            raise PlannerOptionError(f"Budget.time_limit_s must be > 0, got {self.time_limit_s!r}")
        if self.max_iterations is not None and self.max_iterations <= 0:
            raise PlannerOptionError(f"Budget.max_iterations must be > 0, got {self.max_iterations!r}")

    def deadline(self, start: float | None = None) -> float:
        """Absolute ``time.perf_counter()`` value at which the budget is spent."""
        return (time.perf_counter() if start is None else start) + self.time_limit_s


@dataclass
class Plan:
    """The result of one planning call.

    Attributes:
        status: see :class:`PlanStatus`.
        planner: name of the planner that made it.
        waypoints: (k, n) joint angles in rad, start first and goal last, or None.
        cost: the planner's own objective value (nan when nothing was found). The
            benchmark never compares this number: it re-scores every plan with
            ``benchmarks.metrics.evaluate``.
        trajectory: a timed trajectory for planners that produce one.
        stats: the planner's own figures (expansions, iterations, solver status, seconds).
        progress: (time_s, best_cost) pairs for anytime planners.
        message: why, when the status is not ``exact``.
    """

    status: PlanStatus
    planner: str = ""
    waypoints: np.ndarray | None = None
    cost: float = float("nan")
    trajectory: Trajectory | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    progress: list[tuple[float, float]] = field(default_factory=list)
    message: str = ""

    @property
    def solved(self) -> bool:
        return self.status.solved and self.waypoints is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of everything in the plan."""
        return {
            "status": self.status.value,
            "planner": self.planner,
            "cost": _json_float(self.cost),
            "message": self.message,
            "waypoints": None if self.waypoints is None else np.asarray(self.waypoints).tolist(),
            "trajectory": None if self.trajectory is None else self.trajectory.to_dict(),
            "stats": {k: _jsonable(v) for k, v in self.stats.items()},
            "progress": [[float(t), _json_float(c)] for t, c in self.progress],
        }

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)


def _json_float(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, Enum):
        return v.value
    return v

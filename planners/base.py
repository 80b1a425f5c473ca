"""The planner contract: budget in, plan out, and a registry of planners by name.

Every planner is a small object with a ``name`` and ``plan(problem, budget) -> Plan``.
It declares its options as a frozen dataclass (``Options``), so that unknown or badly
typed options are rejected at construction with the list of valid ones, and its
capabilities as class flags (anytime, exact on its discretisation, needs a lattice,
stochastic), in the spirit of OMPL's ``PlannerSpecs``.

Malformed input raises (:class:`PlannerError` and children); infeasibility is a status
(:class:`PlanStatus`), never an exception.
"""

from __future__ import annotations

import dataclasses
import json
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from dynamics.trajectory import Trajectory

if TYPE_CHECKING:
    from planners.problem import Problem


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


@dataclass(frozen=True)
class PlannerOptions:
    """Options every planner accepts.

    Attributes:
        smooth: B-spline smoothing of the returned waypoints, e.g.
            ``{"control_points": 12, "order": 4}``; None keeps the raw path.
    """

    smooth: dict[str, int] | None = None


class Planner(ABC):
    """Base class of every planner.

    Subclasses set ``name``, the capability flags and an ``Options`` dataclass
    (a subclass of :class:`PlannerOptions`), and implement :meth:`solve`.
    :meth:`plan` is the public entry: it checks the start and goal, times the
    solve, and applies the shared post-processing.
    """

    name: ClassVar[str] = ""
    Options: ClassVar[type[PlannerOptions]] = PlannerOptions
    anytime: ClassVar[bool] = False
    exact_on_discretisation: ClassVar[bool] = False
    needs_lattice: ClassVar[bool] = False
    stochastic: ClassVar[bool] = False
    produces_trajectory: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        self.options = make_options(self.Options, options, owner=self.name or type(self).__name__)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"

    def plan(self, problem: Problem, budget: Budget | None = None) -> Plan:
        """Plan from ``problem.start`` to ``problem.goal`` within ``budget``."""
        budget = budget or Budget()
        bad = _check_endpoints(problem)
        if bad is not None:
            bad.planner = self.name
            return bad
        t0 = time.perf_counter()
        plan = self.solve(problem, budget)
        plan.planner = plan.planner or self.name
        plan.stats.setdefault("solve_time_s", time.perf_counter() - t0)
        smooth = getattr(self.options, "smooth", None)
        if smooth and plan.solved and plan.trajectory is None:
            from planners.smoothing import smooth_plan

            plan = smooth_plan(problem, plan, **smooth)
        return plan

    @abstractmethod
    def solve(self, problem: Problem, budget: Budget) -> Plan:
        """Plan; start and goal are known to be valid here."""


def _check_endpoints(problem: Problem) -> Plan | None:
    for which, status in (("start", PlanStatus.INVALID_START), ("goal", PlanStatus.INVALID_GOAL)):
        q = getattr(problem, which)
        reason = problem.invalid_reason(q)
        if reason:
            return Plan(status=status, message=f"{which} configuration is invalid: {reason}")
    return None


# ---------------------------------------------------------------- options


def make_options(cls: type[PlannerOptions], given: dict[str, Any], owner: str) -> PlannerOptions:
    """Build an options dataclass, rejecting unknown names with the list of valid ones."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(given) - set(fields))
    if unknown:
        raise PlannerOptionError(
            f"unknown option(s) {', '.join(unknown)} for planner {owner!r}; "
            f"valid options: {', '.join(sorted(fields)) or '(none)'}"
        )
    try:
        return cls(**given)
    except (TypeError, ValueError) as exc:
        raise PlannerOptionError(f"bad option for planner {owner!r}: {exc}") from exc


def option_defaults(cls: type[PlannerOptions]) -> dict[str, Any]:
    """Name -> default value of every option of an options dataclass."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def parse_option_value(text: str) -> Any:
    """Parse a ``--set key=value`` value: JSON (numbers, true/false, lists, objects), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.strip().lower()
        if low in ("true", "false"):
            return low == "true"
        if low in ("none", "null"):
            return None
        return text


# ---------------------------------------------------------------- registry

_REGISTRY: dict[str, type[Planner]] = {}
_UNAVAILABLE: dict[str, str] = {}


def register_planner(cls: type[Planner] | None = None, *, name: str | None = None) -> Callable:
    """Register a planner class under ``name`` (default ``cls.name``); usable as a decorator."""

    def deco(c: type[Planner]) -> type[Planner]:
        key = name or c.name
        if not key:
            raise PlannerError(f"planner class {c.__name__} has no name")
        _REGISTRY[key] = c
        _UNAVAILABLE.pop(key, None)
        return c

    return deco(cls) if cls is not None else deco


def mark_unavailable(name: str, hint: str) -> None:
    """Record that an optional planner could not be loaded, and how to get it."""
    if name not in _REGISTRY:
        _UNAVAILABLE[name] = hint


def planner_class(name: str) -> type[Planner]:
    _load_builtin()
    try:
        return _REGISTRY[name]
    except KeyError:
        if name in _UNAVAILABLE:
            raise UnknownPlannerError(f"planner {name!r} is not available: {_UNAVAILABLE[name]}") from None
        raise UnknownPlannerError(
            f"unknown planner {name!r}; available planners: {', '.join(available_planners())}"
        ) from None


def get_planner(name: str, **options: Any) -> Planner:
    """The planner registered as ``name``, built with ``options``."""
    return planner_class(name)(**options)


def available_planners() -> list[str]:
    """Names of every registered planner, in registration order."""
    _load_builtin()
    return list(_REGISTRY)


def planner_info(name: str) -> dict[str, Any]:
    """Options (with defaults), capability flags and docstring summary of a planner."""
    cls = planner_class(name)
    doc = (cls.__doc__ or "").strip().splitlines()
    return {
        "name": name,
        "summary": doc[0] if doc else "",
        "options": option_defaults(cls.Options),
        "anytime": cls.anytime,
        "exact_on_discretisation": cls.exact_on_discretisation,
        "needs_lattice": cls.needs_lattice,
        "stochastic": cls.stochastic,
    }


_LOADED = False


def _load_builtin() -> None:
    """Import the built-in planner modules once, so that they register themselves."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    import importlib

    for mod, names, hint in _BUILTIN_MODULES:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            for n in names:
                mark_unavailable(n, f"{hint} ({exc})")


# (module, planner names it registers, install hint when its import fails)
_BUILTIN_MODULES: list[tuple[str, tuple[str, ...], str]] = [
    ("planners.grid_planners", ("dijkstra", "astar", "modified_dijkstra"), "pip install numba"),
    ("planners.ompl_planners", ("rrtstar", "rrtconnect", "informed_rrtstar"), "pip install ompl"),
    ("planners.collocation", ("collocation",), "pip install casadi"),
]

"""The planner contract: budget in, plan out, and a registry of planners by name.

Every planner is a small object with a ``name`` and ``plan(problem, budget) -> Plan``.
It declares its options as a frozen dataclass (``Options``), so that unknown or badly
typed options are rejected at construction with the list of valid ones, and its
capabilities as class flags (anytime, exact on its discretisation, needs a lattice,
stochastic, honours an iteration cap), in the spirit of OMPL's ``PlannerSpecs``.

The records (:class:`Budget`, :class:`Plan`, :class:`PlanStatus`, the errors) live in
:mod:`planners.plan` and are re-exported here.

Malformed input raises (:class:`PlannerError` and children); infeasibility is a status
(:class:`PlanStatus`), never an exception.
"""

from __future__ import annotations

import dataclasses
import json
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from planners.plan import (
    Budget,
    Plan,
    PlannerError,
    PlannerOptionError,
    PlanStatus,
    UnknownPlannerError,
)
from planners.smoothing import smooth_plan

if TYPE_CHECKING:
    from planners.problem import Problem

# the records are re-exported: ``from planners.base import Plan`` keeps working
__all__ = [
    "Budget", "Plan", "PlanStatus", "Planner", "PlannerError", "PlannerOptionError", "PlannerOptions",
    "UnknownPlannerError", "available_planners", "get_planner", "make_options", "mark_unavailable",
    "option_defaults", "parse_option_value", "planner_class", "planner_info", "register_planner",
]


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
    # honours Budget.max_iterations (stops on it, so a seeded run repeats on any machine)
    supports_max_iterations: ClassVar[bool] = False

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
        "supports_max_iterations": cls.supports_max_iterations,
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
    ("planners.grid.grid_planners", ("dijkstra", "astar", "modified_dijkstra"), "pip install numba"),
    ("planners.grid.fast_marching", ("fast_marching",), "pip install scikit-fmm"),
    ("planners.sampling.ompl_planners", ("rrtstar", "rrtconnect", "informed_rrtstar"), "pip install ompl"),
    ("planners.optimisation.collocation", ("collocation",), "pip install casadi"),
]

"""The options of the ``collocation`` planner (one frozen dataclass, validated at construction)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.base import PlannerOptions, get_planner

MODES = ("dynamic", "static")
SCHEMES = ("trapezoidal", "hermite_simpson")
#: the starts of ``multistart = true``, in the order they run; "folds" stands for every fold start
MULTISTART_DEFAULT = ("straight_line", "lattice", "fast_marching", "folds")


@dataclass(frozen=True)
class CollocationOptions(PlannerOptions):
    """Options of the ``collocation`` planner.

    Attributes:
        mode: ``"dynamic"`` (min integral ||W tau||^2 dt at fixed T) or ``"static"`` (path optimisation
            of the static objective).
        N: number of intervals (N+1 knots; Hermite-Simpson adds N midpoints).
        scheme: ``"hermite_simpson"`` (default, 4th order) or ``"trapezoidal"`` (dynamic mode only;
            the static mode always uses the trapezoid sum, the lattice planners' ruler).
        warm_start: name of a registered planner run first (e.g. ``"dijkstra"``); its path, resampled
            to N+1 points by arc length (and timed by the minimum-jerk law in arc length for the dynamic
            mode), is the initial guess. None: the straight joint-space line.
        warm_start_options: options of the warm-start planner, e.g. ``{"resolution_deg": 10}``.
        initial_path: waypoints (k, n), rad, of a path to start from (resampled like a warm start's
            path), e.g. a coarser solve's answer in a refinement sequence; used instead of
            ``warm_start`` (no planner runs); None: not given.
        warm_start_fraction: share of the budget's time the warm-start planner may use, (0, 1).
        multistart: False (one start), True (the starts of ``MULTISTART_DEFAULT``, and ``"warm_start"``
            when the ``warm_start`` option is set) or a list of start
            names: ``"straight_line"``, ``"lattice"`` (``dijkstra``'s path, options in
            ``multistart_options["lattice"]``, default 10 deg), ``"fast_marching"`` (skipped when that
            planner is not registered), ``"warm_start"`` (the ``warm_start`` planner's path), ``"folds"``
            (every fold start) or one fold start ``"fold_jK+"`` / ``"fold_jK-"`` (K = 2..n: the straight
            line with joint K bent by +-``multistart_fold_rad`` at mid-path, sin-shaped, so the elbow or
            wrist starts folded one way or the other). The best answer is returned (an exact one before
            an approximate one, then the lowest cost); ``stats["multistart_costs"]`` holds every start's
            cost (nan when it failed), ``multistart_best`` the winner, ``multistart_spread`` (max - min) /
            min over the solved starts.
        multistart_options: options of the start planners by start name, e.g.
            ``{"lattice": {"resolution_deg": 5}}``.
        multistart_fold_rad: amplitude of the fold starts, rad.
        expand: expand CasADi's MX graph into SX before the solve. The NLP is built once per process for
            its shape (see :mod:`planners.optimisation.solver`), so the expansion is paid once: measured
            (``liftbench perf collocation``) it then wins from the second call. On by default.
        tolerance: Ipopt ``tol`` (scaled problem: objective 1 at the initial guess, torques / tau_max).
        acceptable_tolerance: Ipopt ``acceptable_tol``.
        max_iterations: Ipopt ``max_iter`` per solve. The budget's ``max_iterations`` caps the total over
            every Ipopt run of the call (refinements and multistart included).
        torque_margin: fraction of tau_max kept in reserve at the collocation points, so that the
            limits still hold between them.
        clearance_margin_m: extra clearance from obstacles at the collocation points, m.
        speed_margin: fraction of qd_max (and of qdd_max) kept in reserve at the collocation points and
            between them (0 by default: the NLP bounds the output's Bernstein coefficients, which bound it
            everywhere; the 3e-3 of the sampled bounds used before cost thesis-lift 0.4 % at N = 50).
        elastic_weight: weight (per metre, on the objective scaled to 1 at the guess) of slacks that let
            the obstacle constraints give way during the solve (elastic mode); 0 (default) keeps them
            hard. Elastic mode makes a start through an obstacle well conditioned, but a link piercing a
            thin board pays only about half its thickness whatever it does, a plateau the optimiser can
            stay on (measured on ``shelf``): off by default. A solution with slack left is a collision,
            re-solved with a ten times larger weight within ``max_refinements``, else failed.
        max_refinements: when the dense check finds a limit broken between the collocation points
            (a link cutting an obstacle's corner, a torque, speed or acceleration peak), re-solve from
            the answer with that limit backed off by the measured overshoot, at most this many times.
        acceleration_limits: bound |qdd| by ``problem.qdd_max`` whenever the problem has it (dynamic
            mode). On by default: a problem's limits are all kept; False is for experiments only, and
            the dense check still holds the answer to them.
        segment_checks: points inside every interval (at fractions j / (segment_checks + 1)) where the
            validity constraints (static torques, obstacles) are imposed as well as at the collocation
            points: on the straight segment (static mode) or on the scheme's interpolant (dynamic mode;
            Hermite-Simpson's midpoints are collocation points already).
        verify_samples: samples per interval of the output trajectory.
        check_samples: samples per interval of the dense check (torque, speed, acceleration, bounds).
        verify_tolerance: allowed relative excess of every limit on the dense check: |tau| over tau_max,
            |qd| over qd_max, |qdd| over qdd_max (a joint bound is kept strictly: ``problem.is_valid``).
        residual_tolerance: allowed max |tau(output) - tau(collocated)| / max tau_max: how far the NLP's
            own torques may be from the output trajectory's (a discretisation error, not a limit; above
            it the answer is ``approximate``: increase N).
        ipopt_options: extra Ipopt options (names without the ``ipopt.`` prefix).
    """

    mode: str = "dynamic"
    N: int = 50
    scheme: str = "hermite_simpson"
    warm_start: str | None = None
    warm_start_options: dict[str, Any] = field(default_factory=dict)
    warm_start_fraction: float = 0.3
    initial_path: Any = None
    multistart: bool | list[str] = False
    multistart_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    multistart_fold_rad: float = 1.0
    expand: bool = True
    tolerance: float = 1e-6
    acceptable_tolerance: float = 1e-4
    max_iterations: int = 3000
    torque_margin: float = 1e-3
    clearance_margin_m: float = 1e-3
    acceleration_limits: bool = True
    speed_margin: float = 0.0
    elastic_weight: float = 0.0
    max_refinements: int = 3
    segment_checks: int = 1
    verify_samples: int = 10
    check_samples: int = 100
    verify_tolerance: float = 1e-4
    residual_tolerance: float = 0.02
    ipopt_options: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        if not isinstance(self.N, int) or isinstance(self.N, bool) or self.N < 2:
            raise ValueError(f"N must be an integer >= 2, got {self.N!r}")
        if self.initial_path is not None:
            ip = np.asarray(self.initial_path, dtype=float)
            if ip.ndim != 2 or len(ip) < 2 or not np.all(np.isfinite(ip)):
                raise ValueError(f"initial_path must be (k >= 2, n) finite waypoints, got shape {ip.shape}")
            object.__setattr__(self, "initial_path", tuple(map(tuple, ip.tolist())))
        if self.warm_start is not None and not isinstance(self.warm_start, str):
            raise ValueError(f"warm_start must be a planner name or None, got {self.warm_start!r}")
        if not isinstance(self.warm_start_options, dict):
            raise ValueError(f"warm_start_options must be a dict, got {self.warm_start_options!r}")
        if not (0 < self.warm_start_fraction < 1):
            raise ValueError(f"warm_start_fraction must be in (0, 1), got {self.warm_start_fraction!r}")
        for name in ("tolerance", "acceptable_tolerance", "verify_tolerance", "residual_tolerance",
                     "multistart_fold_rad"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (0 <= self.torque_margin < 1):
            raise ValueError(f"torque_margin must be in [0, 1), got {self.torque_margin!r}")
        if not (self.elastic_weight >= 0):
            raise ValueError(f"elastic_weight must be >= 0, got {self.elastic_weight!r}")
        if not (0 <= self.speed_margin < 1):
            raise ValueError(f"speed_margin must be in [0, 1), got {self.speed_margin!r}")
        if not isinstance(self.max_refinements, int) or self.max_refinements < 0:
            raise ValueError(f"max_refinements must be an integer >= 0, got {self.max_refinements!r}")
        if not (self.clearance_margin_m >= 0):
            raise ValueError(f"clearance_margin_m must be >= 0, got {self.clearance_margin_m!r}")
        if not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ValueError(f"max_iterations must be a positive integer, got {self.max_iterations!r}")
        if not isinstance(self.segment_checks, int) or self.segment_checks < 0:
            raise ValueError(f"segment_checks must be an integer >= 0, got {self.segment_checks!r}")
        for name in ("verify_samples", "check_samples"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 2:
                raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
        if self.ipopt_options is not None and not isinstance(self.ipopt_options, dict):
            raise ValueError(f"ipopt_options must be a dict or None, got {self.ipopt_options!r}")
        if not isinstance(self.multistart_options, dict) or not all(
                isinstance(v, dict) for v in self.multistart_options.values()):
            raise ValueError(f"multistart_options must map start names to option dicts, got "
                             f"{self.multistart_options!r}")
        self.start_names()  # validates multistart
        if self.warm_start is not None:
            # fail at construction, with the registry's message, on an unknown planner or bad options
            get_planner(self.warm_start, **self.warm_start_options)
        if self.start_names():
            for start, planner in (("lattice", "dijkstra"), ("fast_marching", "fast_marching")):
                if start in self.multistart_options and start in self.start_names():
                    try:
                        get_planner(planner, **self.multistart_options[start])
                    except KeyError:  # an unregistered fast_marching is skipped at run time
                        pass

    def start_names(self) -> list[str]:
        """The multistart's start names as given (empty when multistart is off); raises on a bad value."""
        ms = self.multistart
        if ms is False or ms is None:
            return []
        if ms is True:
            return list(MULTISTART_DEFAULT) + (["warm_start"] if self.warm_start is not None else [])
        if not isinstance(ms, list | tuple) or not ms or not all(isinstance(s, str) for s in ms):
            raise ValueError(f"multistart must be true, false or a non-empty list of start names, got {ms!r}")
        known = ("straight_line", "lattice", "fast_marching", "warm_start", "folds")
        for s in ms:
            if s not in known and not _is_fold(s):
                raise ValueError(f"unknown multistart start {s!r}; valid: {', '.join(known)}, fold_jK+ or "
                                 "fold_jK- (K = 2..n)")
        if "warm_start" in ms and self.warm_start is None:
            raise ValueError("multistart start 'warm_start' needs the warm_start option")
        return list(ms)


def _is_fold(name: str) -> bool:
    return (name.startswith("fold_j") and name[-1:] in "+-" and name[6:-1].isdigit()
            and int(name[6:-1]) >= 2)


def fold_joint(name: str) -> tuple[int, float]:
    """(0-based joint index, sign) of a fold start name ``fold_jK+`` / ``fold_jK-``."""
    return int(name[6:-1]) - 1, (1.0 if name[-1] == "+" else -1.0)


__all__ = ["MODES", "MULTISTART_DEFAULT", "SCHEMES", "CollocationOptions", "fold_joint"]

"""The planning problem every planner is given, its validity checks and its static objective.

Angles are radians and torques N·m throughout; degrees live only in scenario files
and at the CLI.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynamics.arm import PlanarArm
from planners.problem.motion import INVALID, TOL_M, TOL_NM, VALID, ValidityData, valid_rows
from planners.problem.obstacles import Box, Circle, Floor, Obstacle
from planners.problem.static_cost import cost_rate_rows, pair_weights, segment_costs

DEFAULT_COST_STEP_RAD = float(np.deg2rad(0.5))
DEFAULT_MOTION_RESOLUTION_RAD = float(np.deg2rad(1.0))


@dataclass
class Problem:
    """A rest-to-rest lifting task for a planar arm.

    Attributes:
        arm: the arm and its payload.
        q_min, q_max: joint bounds, rad, shape (n,).
        tau_max: static/dynamic joint torque limits |tau_j| <= tau_max_j, N·m, shape (n,).
        start, goal: configurations, rad, shape (n,).
        qd_max: optional joint speed limits, rad/s, shape (n,).
        qdd_max: optional joint acceleration limits, rad/s^2, shape (n,).
        obstacles: circles, boxes and floors in the arm's plane.
        link_radius_m: half-thickness of every link for collision checks, m.
        duration_s: T for time-based objectives (fixed-T law, collocation), s.
        torque_weight: W, per-joint weights of the torque objective, shape (n,).
        length_weight: weight on joint-space arc length, (N·m)^2 (same units as the rate).
        motion_resolution_rad: sampling step (inf-norm) of densely sampled motion quantities (the
            evaluator's clearance and torque peaks, drawings); validity itself is certified, not sampled.
        cost_step_rad: largest joint step (2-norm) of the trapezoid rule in :meth:`path_static_cost`.
        name, description: for tables; source: the scenario file it came from.
    """

    arm: PlanarArm
    q_min: np.ndarray
    q_max: np.ndarray
    tau_max: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    qd_max: np.ndarray | None = None
    qdd_max: np.ndarray | None = None
    obstacles: tuple[Obstacle, ...] = ()
    link_radius_m: float = 0.0
    duration_s: float = 2.0
    torque_weight: np.ndarray | None = None
    length_weight: float = 0.0
    motion_resolution_rad: float = DEFAULT_MOTION_RESOLUTION_RAD
    cost_step_rad: float = DEFAULT_COST_STEP_RAD
    name: str = "problem"
    description: str = ""
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.arm.n
        for f in ("q_min", "q_max", "tau_max", "start", "goal", "qd_max", "qdd_max", "torque_weight"):
            v = getattr(self, f)
            if v is None:
                if f == "torque_weight":
                    setattr(self, f, np.ones(n))
                continue
            arr = np.asarray(v, dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise ValueError(f"{f} must have {n} entries (one per joint), got {arr.size}")
            setattr(self, f, arr)
        self.obstacles = tuple(self.obstacles)
        if np.any(self.q_min >= self.q_max):
            raise ValueError("q_min must be below q_max for every joint")
        if np.any(self.tau_max <= 0):
            raise ValueError("tau_max must be positive for every joint")
        if not (self.link_radius_m >= 0):
            raise ValueError(f"link_radius_m must be >= 0, got {self.link_radius_m!r}")

    @property
    def n(self) -> int:
        return self.arm.n

    def replace(self, **changes: Any) -> Problem:
        """A copy with some fields changed (e.g. ``arm=problem.arm.with_payload(10)``)."""
        return dataclasses.replace(self, **changes)

    # ----------------------------------------------------------- validity

    def in_bounds(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.q_min - 1e-12) & (q <= self.q_max + 1e-12), axis=-1)

    def torque_ok(self, q: np.ndarray) -> np.ndarray:
        """|static torque| within its limit on every joint; (..., n) -> (...)."""
        return np.all(np.abs(self.arm.static_torques(q)) <= self.tau_max, axis=-1)

    def link_clearances(self, q: np.ndarray, depth: bool = True) -> np.ndarray:
        """Signed distance of each thickened link to the nearest obstacle, m; (..., n) -> (..., n).

        ``depth=False``: where a link overlaps a box, -link_radius_m instead of the
        penetration depth; the sign, and so validity, is the same. Stock obstacles go through
        the compiled kernels (:mod:`planners.problem.motion`), others through their own
        ``segment_distance``.
        """
        q = np.asarray(q, dtype=float)
        data = self.validity_data()
        flat = q.reshape(-1, self.n)
        d = data.clearances(flat, depth).reshape(q.shape)
        if data.others:
            pts = self.arm.joint_positions(q)
            a, b = pts[..., :-1, :], pts[..., 1:, :]
            for ob in data.others:  # a user's obstacle may take only (a, b)
                d = np.minimum(d, np.asarray(ob.segment_distance(a, b)) - self.link_radius_m)
        return d

    def validity_data(self) -> ValidityData:
        """The constants of validity packed for the compiled kernels (built on each call: cheap)."""
        return ValidityData.of(self)

    def clearance(self, q: np.ndarray) -> np.ndarray:
        """Signed distance of the arm to the nearest obstacle, m (inf without obstacles); (..., n) -> (...)."""
        return np.min(self.link_clearances(q), axis=-1)

    def collision_free(self, q: np.ndarray) -> np.ndarray:
        """No thickened link touches an obstacle; (..., n) -> (...)."""
        if not self.obstacles:
            return np.ones(np.shape(q)[:-1], dtype=bool)
        return np.min(self.link_clearances(q, depth=False), axis=-1) > 0

    def is_valid(self, q: np.ndarray) -> np.ndarray:
        """Inside the bounds, static torques within limits, no link touching an obstacle; (..., n) -> (...)."""
        q = np.asarray(q, dtype=float)
        clear = self.link_clearances(q, depth=False) if self.obstacles else None
        return self.valid_from(q, self.arm.static_torques(q), clear)

    def valid_from(self, q: np.ndarray, tau: np.ndarray, link_clearances: np.ndarray | None) -> np.ndarray:
        """:meth:`is_valid` from precomputed static torques (..., n) and link clearances (..., n) or None.

        For callers that need the torques and clearances anyway (the lattice build), so that
        each is computed once.
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        Q = np.ascontiguousarray(q.reshape(-1, self.n))
        T = np.ascontiguousarray(np.broadcast_to(np.asarray(tau, dtype=float), q.shape).reshape(-1, self.n))
        has = bool(self.obstacles)
        C = T
        if has:
            C = np.ascontiguousarray(np.broadcast_to(np.asarray(link_clearances, float), q.shape).reshape(-1, self.n))
        lo, hi, tm = (np.asarray(x, dtype=float) for x in (self.q_min, self.q_max, self.tau_max))
        out = valid_rows(lo, hi, tm, Q, T, C, has, np.empty(Q.shape[0], np.bool_))
        return out.reshape(lead) if lead else out[0]

    def invalid_reason(self, q: np.ndarray) -> str:
        """Why one configuration (n,) is invalid, in words (degrees and N·m); '' when valid."""
        q = np.asarray(q, dtype=float).reshape(-1)
        reasons = []
        for j in range(self.n):
            if not (self.q_min[j] - 1e-12 <= q[j] <= self.q_max[j] + 1e-12):
                reasons.append(
                    f"joint {j + 1} at {np.rad2deg(q[j]):.3f} deg is outside "
                    f"[{np.rad2deg(self.q_min[j]):.3f}, {np.rad2deg(self.q_max[j]):.3f}] deg"
                )
        tau = self.arm.static_torques(q)
        for j in range(self.n):
            if abs(tau[j]) > self.tau_max[j]:
                reasons.append(
                    f"joint {j + 1} needs {abs(tau[j]):.2f} N·m to hold, over its limit "
                    f"{self.tau_max[j]:.2f} N·m by {abs(tau[j]) - self.tau_max[j]:.2f} N·m"
                )
        if self.obstacles:
            pts = self.arm.joint_positions(q)
            for i in range(self.n):
                for k, ob in enumerate(self.obstacles):
                    d = float(ob.segment_distance(pts[i], pts[i + 1])) - self.link_radius_m
                    if d <= 0:
                        reasons.append(f"link {i + 1} touches obstacle {k + 1} ({ob.kind}), depth {-d:.4f} m")
        return "; ".join(reasons)

    def motion_valid(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """Is the straight joint-space motion qa -> qb certified valid? (..., n) -> (...).

        The certified check of :mod:`planners.problem.motion`: True only when a conservative
        bound proves every configuration of the continuous segment valid (joint bounds, static
        torques, collisions); False when a configuration on it is invalid, or when it comes
        within the check's tolerance (``TOL_M`` m, ``TOL_NM`` N·m) of an obstacle or a limit.
        """
        verdict, _ = self.motion_verdicts(qa, qb)
        return verdict == VALID

    def motion_verdicts(self, qa: np.ndarray, qb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The certified check's verdicts (VALID, INVALID, BELOW_TOLERANCE; int8) and witness
        parameters s in [0, 1] of the motions qa -> qb; (..., n) -> ((...), (...))."""
        qa, qb = np.broadcast_arrays(np.asarray(qa, dtype=float), np.asarray(qb, dtype=float))
        if qa.shape[-1:] != (self.n,):
            raise ValueError(f"motions must be (..., {self.n}), got {qa.shape}")
        shape = qa.shape[:-1]
        verdict, witness = self.validity_data().motions(qa.reshape(-1, self.n), qb.reshape(-1, self.n))
        return verdict.reshape(shape), witness.reshape(shape)

    def motion_invalid_reason(self, qa: np.ndarray, qb: np.ndarray) -> str:
        """Why the motion qa -> qb ((n,) each) is not certified, in words; '' when it is."""
        qa = np.asarray(qa, dtype=float).reshape(-1)
        qb = np.asarray(qb, dtype=float).reshape(-1)
        verdict, s = self.motion_verdicts(qa, qb)
        if int(verdict) == VALID:
            return ""
        q = qa + float(s) * (qb - qa)
        at = f"at {np.round(np.rad2deg(q), 3).tolist()} deg (s = {float(s):.4g} along the motion)"
        if int(verdict) == INVALID:
            return f"{self.invalid_reason(q) or 'invalid configuration'} {at}"
        tm = self.tau_max - np.abs(self.arm.static_torques(q))
        words = [f"joint {j + 1} within {tm[j]:.3g} N·m of its torque limit" for j in range(self.n) if tm[j] < 1e-3]
        if self.obstacles:
            c = self.link_clearances(q)
            words += [f"link {i + 1} within {c[i] * 1e3:.3g} mm of an obstacle" for i in range(self.n) if c[i] < 1e-3]
        return (f"not certified: {', '.join(words) or 'near an obstacle or a limit'} {at}, below the check's "
                f"tolerance ({TOL_M * 1e3:g} mm, {TOL_NM:g} N·m)")

    def path_valid(self, waypoints: np.ndarray) -> bool:
        """Every segment of a (k, n) path is a certified valid motion (one point: a valid configuration)."""
        w = np.asarray(waypoints, dtype=float)
        if len(w) == 1:
            return bool(self.is_valid(w[0]))
        return bool(np.all(self.motion_valid(w[:-1], w[1:])))

    def path_invalid_reason(self, waypoints: np.ndarray) -> str:
        """Why a (k, n) path is not certified valid: its first failing segment and where; '' when valid."""
        w = np.asarray(waypoints, dtype=float)
        if len(w) == 1:
            return self.invalid_reason(w[0])
        verdict, _ = self.motion_verdicts(w[:-1], w[1:])
        bad = np.flatnonzero(verdict != VALID)
        if bad.size == 0:
            return ""
        k = int(bad[0])
        more = f" ({bad.size} of {len(w) - 1} segments fail)" if bad.size > 1 else ""
        return f"segment {k + 1} of {len(w) - 1}: {self.motion_invalid_reason(w[k], w[k + 1])}{more}"

    # ----------------------------------------------------------- objective

    def static_cost_rate(self, q: np.ndarray) -> np.ndarray:
        """c(q) = ||W tau_g(q)||^2 + length_weight, (N·m)^2; (..., n) -> (...)."""
        return self.cost_rate_from(self.arm.static_torques(q))

    def cost_rate_from(self, tau: np.ndarray) -> np.ndarray:
        """:meth:`static_cost_rate` from precomputed static torques (..., n) (compiled:
        :func:`planners.problem.static_cost.cost_rate_rows`, which the lattice build also runs)."""
        tau = np.asarray(tau, dtype=float)
        flat = np.ascontiguousarray(tau.reshape(-1, tau.shape[-1]))
        wt = np.ascontiguousarray(np.broadcast_to(np.asarray(self.torque_weight, dtype=float), (tau.shape[-1],)))
        out = cost_rate_rows(flat, wt, float(self.length_weight), np.empty(flat.shape[0]))
        return out.reshape(tau.shape[:-1]) if tau.ndim > 1 else out[0]

    def path_static_cost(self, waypoints: np.ndarray) -> float:
        """The static objective of a polyline path, (N·m)^2·rad: the one ruler for every planner.

        The trapezoid rule along joint-space arc length, sum over pieces of
        0.5 (c(q_k) + c(q_k+1)) ||q_k+1 - q_k||, where every segment of the path is
        cut into equal pieces of at most ``cost_step_rad`` so that the value does not
        depend on how coarsely the planner placed its waypoints.
        """
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != self.n:
            raise ValueError(f"waypoints must be (k, {self.n}), got {w.shape}")
        if len(w) < 2:
            return 0.0
        return float(np.sum(self.segment_static_cost(w[:-1], w[1:])))

    def segment_static_cost(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """Static objective of straight segments qa -> qb by the subdivided trapezoid rule; (..., n) -> (...)."""
        qa, qb = np.broadcast_arrays(np.asarray(qa, dtype=float), np.asarray(qb, dtype=float))
        length = np.linalg.norm(qb - qa, axis=-1)
        pieces = np.maximum(np.ceil(length / self.cost_step_rad), 1).astype(int)
        out = np.zeros(length.shape)
        flat_p = pieces.reshape(-1)
        for p in np.unique(flat_p):
            sel = (pieces == p)
            a, b = qa[sel], qb[sel]
            t = np.linspace(0.0, 1.0, p + 1)
            pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
            c = self.static_cost_rate(pts)
            trap = (c[:, 0] + c[:, -1]) / 2 + c[:, 1:-1].sum(axis=1)
            out[sel] = trap / p * length[sel]
        return out

    def segment_static_cost_exact(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """The exact integral of c(q) ds along straight segments qa -> qb; (..., n) -> (...).

        With phi_j linear in the segment parameter, ||W tau||^2 is a sum of products of
        cosines, integrated in closed form (:mod:`planners.problem.static_cost`, DESIGN.md: "a closed
        form worth using").
        """
        qa, qb = np.broadcast_arrays(np.asarray(qa, dtype=float), np.asarray(qb, dtype=float))
        P = pair_weights(self.arm.gravity_coefficients(), self.torque_weight)
        qq = np.ascontiguousarray(np.concatenate([qa, qb], axis=-1).reshape(-1, 2 * self.n))
        return segment_costs(P, float(self.length_weight), qq).reshape(qa.shape[:-1])

    def path_static_cost_exact(self, waypoints: np.ndarray) -> float:
        """Exact static objective of a polyline path (closed form per segment)."""
        w = np.asarray(waypoints, dtype=float)
        if len(w) < 2:
            return 0.0
        return float(np.sum(self.segment_static_cost_exact(w[:-1], w[1:])))

    # ----------------------------------------------------------- description

    def describe(self) -> str:
        """A few human-readable lines (degrees at this edge)."""
        deg = np.rad2deg
        lines = [
            f"{self.name}: {self.description}".rstrip(": "),
            f"  arm: {self.n} links, lengths {list(self.arm.lengths)} m, masses {list(self.arm.masses)} kg, "
            f"payload {self.arm.payload} kg, g = {self.arm.gravity} m/s^2",
            f"  joint bounds: {np.round(deg(self.q_min), 3).tolist()} .. {np.round(deg(self.q_max), 3).tolist()} deg",
            f"  torque limits: {self.tau_max.tolist()} N·m",
            f"  start: {np.round(deg(self.start), 3).tolist()} deg   "
            f"(static torques {np.round(self.arm.static_torques(self.start), 2).tolist()} N·m)",
            f"  goal:  {np.round(deg(self.goal), 3).tolist()} deg   "
            f"(static torques {np.round(self.arm.static_torques(self.goal), 2).tolist()} N·m)",
            f"  duration T = {self.duration_s} s, torque weights {self.torque_weight.tolist()}, "
            f"length weight {self.length_weight}",
        ]
        if self.qd_max is not None:
            lines.append(f"  velocity limits: {self.qd_max.tolist()} rad/s")
        if self.qdd_max is not None:
            lines.append(f"  acceleration limits: {self.qdd_max.tolist()} rad/s^2")
        for i, ob in enumerate(self.obstacles):
            lines.append(f"  obstacle {i + 1}: {ob.to_dict()}")
        if self.obstacles:
            lines.append(f"  link radius: {self.link_radius_m} m")
        straight = np.stack([self.start, self.goal])
        lines.append(
            f"  straight joint path: {'valid' if self.path_valid(straight) else 'INVALID'}, "
            f"static cost {self.path_static_cost(straight):.4g} (N·m)^2·rad"
        )
        return "\n".join(lines)


def warmup_problems() -> tuple[Problem, Problem]:
    """Two tiny two-link problems, one free and one with a circle, a box and a floor: what the planners'
    ``warmup()`` plan once per process, so that every kernel a plan runs is compiled before timing."""
    arm = PlanarArm(lengths=[0.5, 0.4], masses=[2.0, 1.0], payload=1.0, gravity=9.81)
    base = {"arm": arm, "q_min": np.radians([-90.0, -150.0]), "q_max": np.radians([90.0, 150.0]),
            "tau_max": np.array([100.0, 50.0]), "start": np.radians([-90.0, 0.0]), "goal": np.radians([60.0, -30.0])}
    return (Problem(**base), Problem(**base, obstacles=(Circle((0.6, -0.3), 0.05), Box((0.5, 0.5), (0.9, 0.55)),
                                                         Floor(-1.2))))

"""Problem families: generators of scenarios from a seed (TOML files, shipped in ``benchmarks/families/``).

A family states a distribution of lifting tasks; ``liftbench generate FAMILY --count N
--seed S --out DIR`` draws N scenarios from it and writes them as ordinary scenario files
(plus ``parameters.csv``), and a suite may name it (``families = [...]``, see
:mod:`benchmarks.suites`). Every drawn scenario is checked before it is kept: start and
goal valid (``Problem.is_valid``, via the scenario loader), and connected on a coarse
lattice (the grid planners' lattice at ``check_resolution_deg``, edges checked lazily by
:func:`lattice_path`); with
``task.require_detour`` the straight joint motion from start to goal must also be invalid,
so that the limits or the obstacles matter. A rejected draw is counted by reason and the
scenario is drawn again; after ``max_attempts`` draws of one scenario the family is an
error that names the reasons (not a hang).

Determinism: scenario ``i`` of seed ``S`` uses its own generator,
``numpy.random.default_rng(SeedSequence([S, i]))``, for all its draws (rejected ones
included), so it depends on (family, S, i) only, not on the count, the order or the number
of worker processes.

Distributions. Wherever the schema says *dist*, a value is one of::

    0.4                          # fixed
    { min = 0.3, max = 0.5 }     # uniform in [min, max] (integers: each integer equally likely)
    { choices = [3, 4] }         # one of the values, equally likely

A *per-joint dist* is a dist (drawn independently for every joint) or a list with one dist
per joint; when ``arm.links`` varies, such a list needs as many entries as the largest
number of links, and the first n are used.

Format (units in the names; angles in degrees, as in scenario files)::

    name = "clutter-3r"               # default: the file name
    description = "one line"
    max_attempts = 100                # draws per scenario before giving up (default 100)
    check_resolution_deg = 12         # the feasibility lattice's spacing (default 12)

    [arm]
    links = 3                         # int dist, number of links (>= 2 for tip goals)
    lengths_m = [{ min = 0.35, max = 0.45 }, 0.35, 0.25]   # per-joint dist, > 0
    masses_kg = { min = 2, max = 4 }  # per-joint dist, > 0
    payload_kg = { min = 2, max = 8 } # dist, >= 0 (default 0)
    gravity_mps2 = 9.81               # dist, >= 0 (default 9.81)
    link_radius_m = 0.02              # dist, >= 0 (default 0)

    [limits]
    joint_min_deg = [-90, -150, -150] # per-joint dist
    joint_max_deg = [90, 150, 150]    # per-joint dist (every draw must exceed joint_min_deg)
    torque_fraction = { min = 0.6, max = 0.9 }
                                      # per-joint dist, > 0: torque_max_j = fraction_j x the worst
                                      # static torque of joint j with the payload, sum_{k >= j} |k_k|
                                      # (every outer link horizontal); below 1 some postures
                                      # cannot be held
    velocity_max_radps = 2.0          # per-joint dist, > 0, optional
    acceleration_max_radps2 = 8.0     # per-joint dist, > 0, optional
    motion_resolution_deg = 1.0       # dist, > 0, optional

    [task]
    duration_s = { min = 1.5, max = 3 }   # dist, > 0 (default 2)
    require_detour = false            # reject draws whose straight joint motion is valid
    start = { kind = "joint", deg = [-90, 0, 0] }
                                      # kind "joint": deg = per-joint dist, or
    goal = { kind = "tip", x_m = { min = 0.3, max = 0.6 }, y_m = { min = 0.1, max = 0.5 },
             elbow = "either", outer_angles_deg = { min = -45, max = 45 } }
                                      # kind "tip": the tip at (x_m, y_m) (dists, m) by planar IK
                                      # (dynamics.ik.planar_ik): outer_angles_deg (dist, default
                                      # {min = -90, max = 90}) gives the absolute angle of each of
                                      # links 3..n, elbow "up" (q_2 <= 0), "down" (q_2 >= 0) or
                                      # "either" (drawn); out of reach = a rejected draw

    [objective]
    torque_weight = 1.0               # per-joint dist, >= 0 (default 1)
    length_weight = 0.0               # dist, >= 0 (default 0)

    [[obstacles]]                     # layouts, placed relative to the straight motion
    kind = "circle"                   # circle, box, shelf, floor, or a list of them (one drawn
                                      # per obstacle; the fields of every listed kind are needed)
    count = { min = 1, max = 3 }      # int dist, >= 0 (default 1)
    at = { min = 0.25, max = 0.75 }   # dist in [0, 1]: where along the straight joint motion
                                      # start -> goal (0 = start) (default {min = 0.25, max = 0.75})
    reach = { min = 0.5, max = 1 }    # dist in [0, 1]: which point of the arm at that moment,
                                      # as a fraction of its length from the base (default 1: the tip)
    offset_m = { min = 0, max = 0.05 }# dist, >= 0: the centre is moved this far from that point,
                                      # in a uniformly drawn direction (default 0)
    radius_m = { min = 0.04, max = 0.08 }         # circle: radius, m
    width_m = 0.1                                 # box: width and height, m (centred on the point)
    height_m = 0.1
    length_m = 0.5                                # shelf: a horizontal board through the point,
    thickness_m = 0.04                            #   length x thickness, m; along (dist in [0, 1],
    along = 0.5                                   #   default 0.5): where the point sits on the board
    clearance_m = 0.05                            # floor: this far (plus the link radius) below the lowest
                                                  #   joint or tip at start and goal (at, reach,
                                                  #   offset_m unused)

A bad file raises :class:`FamilyError` (a :class:`benchmarks.scenarios.ScenarioError`)
naming the file, the field and the reason, like a bad scenario.
"""

from __future__ import annotations

import collections
import math
import time
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.scenarios import Field, ScenarioError, _Checker, problem_from_dict, scenario_to_toml
from dynamics.arm import PlanarArm
from dynamics.ik import planar_ik

FAMILY_DIR = Path(__file__).parent / "families"
DEFAULT_MAX_ATTEMPTS = 100
DEFAULT_CHECK_RESOLUTION_DEG = 12.0
# rejection reasons, in the order they are tested
REASONS = ("tip_out_of_reach", "start_invalid", "goal_invalid", "obstacle_on_start_or_goal", "straight_motion_valid",
           "not_connected", "check_undecided")


class FamilyError(ScenarioError):
    """A family file that cannot be used, or a family none of whose draws is feasible."""


class _FamilyChecker(_Checker):
    def fail(self, field: str, reason: str):
        raise FamilyError(self.source, field, reason)


# ---------------------------------------------------------------- distributions


@dataclass(frozen=True)
class Dist:
    """A value drawn per scenario: ``lo == hi`` fixed, uniform in [lo, hi], or one of ``choices``."""

    lo: float = 0.0
    hi: float = 0.0
    choices: tuple[Any, ...] | None = None
    integer: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choices is not None:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.lo == self.hi:
            return int(self.lo) if self.integer else float(self.lo)
        if self.integer:
            return int(rng.integers(int(self.lo), int(self.hi) + 1))
        return float(rng.uniform(self.lo, self.hi))

    @property
    def low(self) -> float:
        return min(self.choices) if self.choices is not None else self.lo

    @property
    def high(self) -> float:
        return max(self.choices) if self.choices is not None else self.hi


@dataclass(frozen=True)
class FField:
    """A family field: ``kind`` is dist, int (integer dist), joint (per-joint dist), str, bool, count, number."""

    kind: str
    required: bool = False
    positive: bool = False
    nonneg: bool = False
    unit: bool = False  # within [0, 1]
    default: Any = None


FAMILY_SCHEMA: dict[str, dict[str, FField]] = {
    "": {"name": FField("str"), "description": FField("str", default=""),
         "max_attempts": FField("count", default=DEFAULT_MAX_ATTEMPTS),
         "check_resolution_deg": FField("number", positive=True, default=DEFAULT_CHECK_RESOLUTION_DEG)},
    "arm": {"links": FField("int", True, positive=True), "lengths_m": FField("joint", True, positive=True),
            "masses_kg": FField("joint", True, positive=True),
            "payload_kg": FField("dist", nonneg=True, default=Dist(0.0, 0.0)),
            "gravity_mps2": FField("dist", nonneg=True, default=Dist(9.81, 9.81)),
            "link_radius_m": FField("dist", nonneg=True, default=Dist(0.0, 0.0))},
    "limits": {"joint_min_deg": FField("joint", True), "joint_max_deg": FField("joint", True),
               "torque_fraction": FField("joint", True, positive=True),
               "velocity_max_radps": FField("joint", positive=True),
               "acceleration_max_radps2": FField("joint", positive=True),
               "motion_resolution_deg": FField("dist", positive=True)},
    "task": {"duration_s": FField("dist", positive=True, default=Dist(2.0, 2.0)),
             "require_detour": FField("bool", default=False), "start": FField("end", True),
             "goal": FField("end", True)},
    "objective": {"torque_weight": FField("joint", nonneg=True, default=Dist(1.0, 1.0)),
                  "length_weight": FField("dist", nonneg=True, default=Dist(0.0, 0.0))},
}
END_SCHEMA: dict[str, dict[str, FField]] = {
    "joint": {"deg": FField("joint", True)},
    "tip": {"x_m": FField("dist", True), "y_m": FField("dist", True), "elbow": FField("str", default="either"),
            "outer_angles_deg": FField("dist", default=Dist(-90.0, 90.0))},
}
ELBOWS = {"up": (-1,), "down": (1,), "either": (-1, 1)}
LAYOUT_COMMON: dict[str, FField] = {
    "count": FField("int", nonneg=True, default=Dist(1, 1, integer=True)),
    "at": FField("dist", unit=True, default=Dist(0.25, 0.75)),
    "reach": FField("dist", unit=True, default=Dist(1.0, 1.0)),
    "offset_m": FField("dist", nonneg=True, default=Dist(0.0, 0.0)),
}
LAYOUT_SCHEMA: dict[str, dict[str, FField]] = {
    "circle": {"radius_m": FField("dist", True, positive=True)},
    "box": {"width_m": FField("dist", True, positive=True), "height_m": FField("dist", True, positive=True)},
    "shelf": {"length_m": FField("dist", True, positive=True), "thickness_m": FField("dist", True, positive=True),
              "along": FField("dist", unit=True, default=Dist(0.5, 0.5))},
    "floor": {"clearance_m": FField("dist", True, nonneg=True)},
}


@dataclass(frozen=True)
class Family:
    """A validated family (see the module docstring for the format).

    Attributes:
        name, description, source: as in the file (source: its path).
        fields: "section.key" -> the parsed value (Dist, tuple of Dist per joint, str, bool, number).
        start, goal: (kind, {key: parsed value}) of the task's ends.
        obstacles: per layout, (kinds tuple, {key: parsed value}).
        links: the possible numbers of links.
    """

    name: str
    description: str
    source: str
    fields: dict[str, Any]
    start: tuple[str, dict[str, Any]]
    goal: tuple[str, dict[str, Any]]
    obstacles: tuple[tuple[tuple[str, ...], dict[str, Any]], ...]
    links: tuple[int, ...]

    @property
    def max_attempts(self) -> int:
        return int(self.fields["max_attempts"])

    @property
    def check_resolution_deg(self) -> float:
        return float(self.fields["check_resolution_deg"])


# ---------------------------------------------------------------- loading


def list_families() -> list[str]:
    """Names of the shipped families."""
    return sorted(p.stem for p in FAMILY_DIR.glob("*.toml"))


def family_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise FamilyError(str(p), "", "no such family file")
        return p
    shipped = FAMILY_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return shipped
    raise FamilyError("", "", f"unknown family {str(name_or_path)!r}; shipped families: {', '.join(list_families())}")


def load_family(name_or_path: str | Path) -> Family:
    """Read and validate a shipped family by name, or a family file by path (raises :class:`FamilyError`)."""
    path = family_path(name_or_path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise FamilyError(str(path), "", f"not valid TOML: {exc}") from None
    return family_from_dict(raw, str(path), default_name=path.stem)


def _spec_field(f: FField) -> Field:
    return Field("float", positive=f.positive, nonneg=f.nonneg)


def _dist(chk: _FamilyChecker, name: str, v: Any, f: FField, integer: bool = False) -> Dist:
    spec = _spec_field(f)

    def num(where: str, x: Any) -> float:
        x = chk.number(where, x, spec)
        if integer and x != int(x):
            chk.fail(where, f"must be an integer, got {x:g}")
        if f.unit and not 0.0 <= x <= 1.0:
            chk.fail(where, f"must be within [0, 1], got {x:g}")
        return x

    if isinstance(v, dict):
        keys = set(v)
        if keys == {"choices"}:
            c = v["choices"]
            if not isinstance(c, list) or not c:
                chk.fail(f"{name}.choices", f"must be a non-empty list of numbers, got {c!r}")
            vals = tuple(num(f"{name}.choices[{i}]", x) for i, x in enumerate(c))
            return Dist(choices=tuple(int(x) for x in vals) if integer else vals, integer=integer)
        for k in keys - {"min", "max"}:
            chk.unknown(f"{name}.{k}", [f"{name}.min", f"{name}.max", f"{name}.choices"])
        for k in ("min", "max"):
            if k not in v:
                chk.fail(f"{name}.{k}", "missing (a range needs min and max)")
        lo, hi = num(f"{name}.min", v["min"]), num(f"{name}.max", v["max"])
        if lo > hi:
            chk.fail(name, f"range min {lo:g} > max {hi:g}")
        return Dist(lo, hi, integer=integer)
    x = num(name, v)
    return Dist(x, x, integer=integer)


def _value(chk: _FamilyChecker, name: str, v: Any, f: FField, max_links: int) -> Any:
    if f.kind == "dist":
        return v if isinstance(v, Dist) else _dist(chk, name, v, f)
    if f.kind == "int":
        return v if isinstance(v, Dist) else _dist(chk, name, v, f, integer=True)
    if f.kind == "joint":
        if isinstance(v, list):
            if len(v) != max_links:
                chk.fail(name, f"must have {max_links} entries, one per joint (or be one distribution for every "
                               f"joint), got {len(v)}")
            return tuple(_dist(chk, f"{name}[{i}]", x, f) for i, x in enumerate(v))
        return _dist(chk, name, v, f)
    if f.kind == "str":
        if not isinstance(v, str):
            chk.fail(name, f"must be a string, got {v!r}")
        return v
    if f.kind == "bool":
        if not isinstance(v, bool):
            chk.fail(name, f"must be true or false, got {v!r}")
        return v
    if f.kind == "count":
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            chk.fail(name, f"must be a positive integer, got {v!r}")
        return v
    if f.kind == "number":
        return chk.number(name, v, _spec_field(f))
    raise AssertionError(f.kind)


def _table(chk: _FamilyChecker, where: str, table: Any, fields: dict[str, FField], max_links: int,
           extra: tuple[str, ...] = ()) -> dict[str, Any]:
    if not isinstance(table, dict):
        chk.fail(where, "must be a table")
    pre = f"{where}." if where else ""
    for key in table:
        if key not in fields and key not in extra:
            chk.unknown(f"{pre}{key}", [f"{pre}{k}" for k in (*extra, *fields)])
    out: dict[str, Any] = {}
    for key, f in fields.items():
        if f.kind == "end":
            continue
        if key not in table:
            if f.required:
                chk.fail(f"{pre}{key}", "missing (required)")
            out[key] = f.default
            continue
        out[key] = _value(chk, f"{pre}{key}", table[key], f, max_links)
    return out


def family_from_dict(raw: dict[str, Any], source: str = "", default_name: str = "family") -> Family:
    """Validate a raw family table and build the :class:`Family` (raises :class:`FamilyError`)."""
    chk = _FamilyChecker(source)
    for key in raw:
        if key == "obstacles":
            continue
        if key in FAMILY_SCHEMA and key:
            if not isinstance(raw[key], dict):
                chk.fail(key, "must be a table ([section])")
        elif key not in FAMILY_SCHEMA[""]:
            chk.unknown(key, [*(k for k in FAMILY_SCHEMA if k), "obstacles", *FAMILY_SCHEMA[""]])
    for sec, fields in FAMILY_SCHEMA.items():
        if sec and sec not in raw and any(f.required for f in fields.values()):
            chk.fail(sec, "missing section")
    arm_raw = raw.get("arm", {})
    if "links" not in arm_raw:
        chk.fail("arm.links", "missing (required)")
    links_d = _dist(chk, "arm.links", arm_raw["links"], FAMILY_SCHEMA["arm"]["links"], integer=True)
    links = tuple(links_d.choices) if links_d.choices is not None else tuple(range(int(links_d.lo),
                                                                                   int(links_d.hi) + 1))
    max_links = max(links)
    fields: dict[str, Any] = {}
    for sec, sfields in FAMILY_SCHEMA.items():
        vals = _table(chk, sec, raw if sec == "" else raw.get(sec, {}), sfields, max_links,
                      extra=("obstacles", *(k for k in FAMILY_SCHEMA if k)) if sec == "" else ())
        fields.update({(f"{sec}.{k}" if sec else k): v for k, v in vals.items()})
    lo, hi = fields["limits.joint_min_deg"], fields["limits.joint_max_deg"]
    for j in range(max_links):
        a = (lo[j] if isinstance(lo, tuple) else lo).high
        b = (hi[j] if isinstance(hi, tuple) else hi).low
        if a >= b:
            chk.fail("limits.joint_min_deg", f"joint {j + 1}: a draw of the minimum ({a:g} deg) can reach the "
                                             f"maximum ({b:g} deg); every minimum must stay below every maximum")
    task = raw["task"]
    ends = []
    for which in ("start", "goal"):
        where = f"task.{which}"
        if which not in task:
            chk.fail(where, "missing (required)")
        t = task[which]
        if not isinstance(t, dict):
            chk.fail(where, "must be a table, e.g. { kind = \"joint\", deg = [...] }")
        kind = t.get("kind")
        if kind not in END_SCHEMA:
            chk.fail(f"{where}.kind", f"must be one of {', '.join(END_SCHEMA)}, got {kind!r}")
        vals = _table(chk, where, t, END_SCHEMA[kind], max_links, extra=("kind",))
        if kind == "tip":
            if vals["elbow"] not in ELBOWS:
                chk.fail(f"{where}.elbow", f"must be one of {', '.join(ELBOWS)}, got {vals['elbow']!r}")
            if min(links) < 2:
                chk.fail(f"{where}.kind", "a tip position needs at least 2 links")
        ends.append((kind, vals))
    obstacles = _layouts(chk, raw.get("obstacles", []), max_links)
    name = fields["name"] or default_name
    return Family(name=name, description=fields["description"], source=source, fields=fields, start=ends[0],
                  goal=ends[1], obstacles=obstacles, links=links)


def _layouts(chk: _FamilyChecker, items: Any, max_links: int) -> tuple:
    if not isinstance(items, list):
        chk.fail("obstacles", "must be an array of tables ([[obstacles]])")
    out = []
    for i, item in enumerate(items):
        where = f"obstacles[{i}]"
        if not isinstance(item, dict):
            chk.fail(where, "must be a table")
        kind = item.get("kind")
        kinds = tuple(kind) if isinstance(kind, list) else (kind,)
        if not kinds or any(k not in LAYOUT_SCHEMA for k in kinds):
            chk.fail(f"{where}.kind", f"must be one of {', '.join(LAYOUT_SCHEMA)} or a list of them, got {kind!r}")
        fields = dict(LAYOUT_COMMON)
        for k in kinds:
            fields.update(LAYOUT_SCHEMA[k])
        out.append((kinds, _table(chk, where, item, fields, max_links, extra=("kind",))))
    return tuple(out)


# ---------------------------------------------------------------- drawing


@dataclass(frozen=True)
class GeneratedScenario:
    """One kept draw of a family.

    Attributes:
        name: scenario name, ``<label>/<index:04d>``.
        index: i, its position (its generator is seeded with (seed, i)).
        table: the scenario's TOML table (what ``problem_from_dict`` reads).
        params: the drawn parameters (a row of ``parameters.csv``, :data:`FAMILY_PARAMS_COLUMNS`).
        attempts: draws used (1 = the first was kept).
        rejections: reason -> number of rejected draws before it.
    """

    name: str
    index: int
    table: dict[str, Any]
    params: dict[str, Any]
    attempts: int
    rejections: dict[str, int]


@dataclass(frozen=True)
class Generation:
    """The scenarios drawn from a family for one (seed, count)."""

    family: Family
    label: str
    seed: int
    scenarios: tuple[GeneratedScenario, ...]
    seconds: float = math.nan

    @property
    def attempts(self) -> int:
        return sum(s.attempts for s in self.scenarios)

    @property
    def rejections(self) -> dict[str, int]:
        tot: collections.Counter = collections.Counter()
        for s in self.scenarios:
            tot.update(s.rejections)
        return {r: tot[r] for r in REASONS if tot[r]}

    def summary(self) -> str:
        rej = self.rejections
        n_rej = sum(rej.values())
        why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in rej.items())
        return (f"{len(self.scenarios)} scenarios of family {self.family.name!r} (seed {self.seed}): "
                f"{self.attempts} draws, {n_rej} rejected" + (f" ({why})" if why else ""))


def _joint(v: Any, n: int, rng: np.random.Generator) -> list[float]:
    if isinstance(v, tuple):
        return [float(d.draw(rng)) for d in v[:n]]
    return [float(v.draw(rng)) for _ in range(n)]


def _r(x: Any, nd: int) -> Any:
    if isinstance(x, list | tuple | np.ndarray):
        return [_r(v, nd) for v in x]
    return round(float(x), nd) + 0.0  # + 0.0: no "-0.0" in files


class _Reject(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason


def _worst_static_torques(lengths: list[float], masses: list[float], payload: float, gravity: float) -> np.ndarray:
    """sum_{k >= j} |k_k|: joint j's static torque with every outer link horizontal, N·m, (n,)."""
    k = np.abs(PlanarArm(lengths, masses, payload, gravity).gravity_coefficients())
    return np.cumsum(k[::-1])[::-1]


def _end(fam_end: tuple[str, dict[str, Any]], n: int, lengths: list[float], rng: np.random.Generator) -> list[float]:
    kind, v = fam_end
    if kind == "joint":
        return _joint(v["deg"], n, rng)
    tip = (float(v["x_m"].draw(rng)), float(v["y_m"].draw(rng)))
    outer = np.deg2rad([float(v["outer_angles_deg"].draw(rng)) for _ in range(n - 2)])
    signs = ELBOWS[v["elbow"]]
    sign = signs[int(rng.integers(len(signs)))] if len(signs) > 1 else signs[0]
    q = planar_ik(lengths, tip, outer, sign)
    if q is None:
        raise _Reject("tip_out_of_reach")
    return np.rad2deg(q).tolist()


def _point_on_arm(arm: PlanarArm, q: np.ndarray, reach: float) -> np.ndarray:
    """The point a fraction ``reach`` of the arm's length from the base, at configuration q, m (2,)."""
    pts = arm.joint_positions(q)
    L = np.asarray(arm.lengths)
    d = reach * L.sum()
    cum = np.concatenate([[0.0], np.cumsum(L)])
    j = int(np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(L) - 1))
    t = (d - cum[j]) / L[j]
    return pts[j] + t * (pts[j + 1] - pts[j])


# searches of the lazy feasibility check before a draw counts as undecided (and is rejected: only draws
# with a found valid path are kept)
CHECK_ROUNDS = 30
PLACEMENT_TRIES = 20  # draws of one obstacle before the whole draw is rejected


def _clear_of(ob: Any, segments: list[tuple[np.ndarray, np.ndarray]], radius: float) -> bool:
    return all(float(np.min(ob.segment_distance(p0, p1))) - radius > 1e-3 for p0, p1 in segments)


def _obstacles(fam: Family, arm: PlanarArm, q0: np.ndarray, q1: np.ndarray, radius: float,
               rng: np.random.Generator) -> list[dict[str, Any]]:
    """The drawn obstacles as scenario tables; each is redrawn (up to PLACEMENT_TRIES) until it clears the
    arm at start and goal, else the draw is rejected."""
    from planners.problem.obstacles import Box, Circle

    ends = [arm.joint_positions(q0), arm.joint_positions(q1)]
    segments = [(pts[:-1], pts[1:]) for pts in ends]
    out: list[dict[str, Any]] = []
    for kinds, v in fam.obstacles:
        for _ in range(int(v["count"].draw(rng))):
            kind = kinds[int(rng.integers(len(kinds)))] if len(kinds) > 1 else kinds[0]
            if kind == "floor":
                low = min(float(pts[:, 1].min()) for pts in ends)
                out.append({"kind": "floor", "height_m": _r(low - radius - v["clearance_m"].draw(rng), 4)})
                continue
            for _try in range(PLACEMENT_TRIES):
                s, reach = v["at"].draw(rng), v["reach"].draw(rng)
                p = _point_on_arm(arm, q0 + s * (q1 - q0), reach)
                off, ang = v["offset_m"].draw(rng), rng.uniform(0.0, 2 * np.pi)
                c = p + off * np.array([np.cos(ang), np.sin(ang)])
                if kind == "circle":
                    item = {"kind": "circle", "center_m": _r(c, 4), "radius_m": _r(v["radius_m"].draw(rng), 4)}
                    ob = Circle(tuple(item["center_m"]), item["radius_m"])
                else:
                    if kind == "box":
                        half = np.array([v["width_m"].draw(rng), v["height_m"].draw(rng)]) / 2
                        lo, hi = c - half, c + half
                    else:  # shelf: a horizontal board through c, c at fraction `along` of its length
                        length, thick = v["length_m"].draw(rng), v["thickness_m"].draw(rng)
                        along = v["along"].draw(rng)
                        lo = np.array([c[0] - along * length, c[1] - thick / 2])
                        hi = np.array([c[0] + (1 - along) * length, c[1] + thick / 2])
                    item = {"kind": "box", "min_m": _r(lo, 4), "max_m": _r(hi, 4)}
                    ob = Box(tuple(item["min_m"]), tuple(item["max_m"]))
                if _clear_of(ob, segments, radius):
                    out.append(item)
                    break
            else:
                raise _Reject("obstacle_on_start_or_goal")
    return out


def _draw(fam: Family, rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, Any]]:
    """One draw: (scenario table, parameters); raises _Reject for a draw out of reach."""
    f = fam.fields
    n = int(f["arm.links"].draw(rng))
    lengths = _r(_joint(f["arm.lengths_m"], n, rng), 4)
    masses = _r(_joint(f["arm.masses_kg"], n, rng), 3)
    payload = _r(f["arm.payload_kg"].draw(rng), 3)
    gravity = _r(f["arm.gravity_mps2"].draw(rng), 4)
    radius = _r(f["arm.link_radius_m"].draw(rng), 4)
    qmin = _r(_joint(f["limits.joint_min_deg"], n, rng), 3)
    qmax = _r(_joint(f["limits.joint_max_deg"], n, rng), 3)
    frac = _joint(f["limits.torque_fraction"], n, rng)
    tau = _r(np.asarray(frac) * _worst_static_torques(lengths, masses, payload, gravity), 3)
    tau = [max(t, 1e-3) for t in tau]
    table: dict[str, Any] = {
        "arm": {"lengths_m": lengths, "masses_kg": masses, "payload_kg": payload, "gravity_mps2": gravity,
                "link_radius_m": radius},
        "limits": {"joint_min_deg": qmin, "joint_max_deg": qmax, "torque_max_Nm": tau},
    }
    for key in ("velocity_max_radps", "acceleration_max_radps2"):
        if f[f"limits.{key}"] is not None:
            table["limits"][key] = _r(_joint(f[f"limits.{key}"], n, rng), 3)
    if f["limits.motion_resolution_deg"] is not None:
        table["limits"]["motion_resolution_deg"] = _r(f["limits.motion_resolution_deg"].draw(rng), 4)
    start = _r(_end(fam.start, n, lengths, rng), 3)
    goal = _r(_end(fam.goal, n, lengths, rng), 3)
    table["task"] = {"start_deg": start, "goal_deg": goal, "duration_s": _r(f["task.duration_s"].draw(rng), 3)}
    table["objective"] = {"torque_weight": _r(_joint(f["objective.torque_weight"], n, rng), 4),
                          "length_weight": _r(f["objective.length_weight"].draw(rng), 4)}
    arm = PlanarArm(lengths, masses, payload, gravity)
    # bounds and static torques of the ends first (cheap); the loader checks everything again
    from planners.problem import Problem

    ends = np.deg2rad([start, goal])
    bare = Problem(arm=arm, q_min=np.deg2rad(qmin), q_max=np.deg2rad(qmax), tau_max=np.asarray(tau),
                   start=ends[0], goal=ends[1])
    ok = bare.in_bounds(ends) & bare.torque_ok(ends)
    if not ok.all():
        raise _Reject("start_invalid" if not ok[0] else "goal_invalid")
    obstacles = _obstacles(fam, arm, ends[0], ends[1], radius, rng)
    if obstacles:
        table["obstacles"] = obstacles
    params = {"n_links": n, "lengths_m": lengths, "masses_kg": masses, "payload_kg": payload,
              "gravity_mps2": gravity, "link_radius_m": radius, "torque_fraction": _r(frac, 4),
              "torque_max_Nm": tau, "velocity_max_radps": table["limits"].get("velocity_max_radps"),
              "acceleration_max_radps2": table["limits"].get("acceleration_max_radps2"),
              "duration_s": table["task"]["duration_s"], "start_deg": start, "goal_deg": goal,
              "start_tip_m": _r(arm.joint_positions(np.deg2rad(start))[-1], 4),
              "goal_tip_m": _r(arm.joint_positions(np.deg2rad(goal))[-1], 4),
              "n_obstacles": len(obstacles), "obstacles": obstacles}
    return table, params


def lattice_path(problem: Any, resolution_deg: float, max_rounds: int = 2000) -> np.ndarray | bool | None:
    """A valid path (k, n) rad from start to goal through the joint lattice at ``resolution_deg``, or None.

    The lattice is the one of the grid planners (nodes q_min + k delta, the 3^n - 1 neighbour
    steps, :func:`planners.grid.lattice.lattice_shape` and ``direction_steps``); its edges are
    checked lazily: the cheapest path over the valid nodes (edge cost the trapezoid of the
    static cost rate; the grid planners' search kernel) is checked segment by segment with
    ``problem.motion_valid``, the invalid edges (and the other edges at their nodes, checked
    in the same batch) are removed and the search repeated. An edge is
    removed only when its motion is invalid, so None means that start and goal are not
    connected on the lattice (joined to their nearest valid nodes by valid straight segments),
    and a returned path is valid (every segment checked). False: undecided after
    ``max_rounds`` searches.
    """
    from planners.grid.lattice import direction_steps, lattice_shape
    from planners.grid.search_kernel import StrideGraph, search

    res = float(np.deg2rad(resolution_deg))
    shape = lattice_shape(problem.q_min, problem.q_max, res)
    N = int(np.prod(shape))
    idx = np.arange(N).reshape(shape)
    q = problem.q_min + np.stack(np.unravel_index(np.arange(N), shape), axis=-1) * res
    valid = np.asarray(problem.is_valid(q), dtype=bool)
    rate = problem.static_cost_rate(q)
    ends = []
    for qe in (problem.start, problem.goal):
        cand = np.flatnonzero(valid)
        dist = np.linalg.norm(q[cand] - qe, axis=1)
        near = np.argpartition(dist, min(8, dist.size - 1))[:8] if dist.size > 8 else np.arange(dist.size)
        order = cand[near[np.lexsort((cand[near], dist[near]))]]  # nearest first, ties to the lower index
        ok = np.asarray(problem.motion_valid(np.broadcast_to(qe, q[order].shape), q[order]), dtype=bool)
        if not ok.any():
            return None
        ends.append(int(order[np.argmax(ok)]))
    steps = direction_steps(problem.n)
    D = len(steps)
    F = D // 2  # steps[F + f] is forward step f (positive index offset); steps[D - 1 - k] = -steps[k]
    strides = np.array([int(np.prod(shape[i + 1:])) for i in range(len(shape))], dtype=np.int64)
    dir_offset = steps @ strides
    dir_length = np.linalg.norm(steps, axis=1) * res
    bits = np.zeros((N, (D + 7) // 8), dtype=np.uint8)
    eid = np.full((F, N), -1, dtype=np.int64)  # edge id of (forward direction, lower node)
    a_l, f_l = [], []
    count = 0
    for f in range(F):
        d = F + f
        sa = tuple(slice(max(0, -o), m - max(0, o)) for o, m in zip(steps[d], shape, strict=True))
        ea = idx[sa].ravel()
        ea = ea[valid[ea] & valid[ea + dir_offset[d]]]
        eid[f, ea] = np.arange(count, count + ea.size)
        count += ea.size
        a_l.append(ea)
        f_l.append(np.full(ea.size, f))
        bits[ea, d >> 3] |= np.uint8(1 << (d & 7))
        o = D - 1 - d
        bits[ea + dir_offset[d], o >> 3] |= np.uint8(1 << (o & 7))
    a, fd = np.concatenate(a_l), np.concatenate(f_l)
    b = a + dir_offset[F + fd]
    checked = np.zeros(count, dtype=bool)
    alive = np.ones(count, dtype=bool)
    fwd_off = dir_offset[F:]
    off_order = np.argsort(fwd_off)
    graph = StrideGraph(np.where(valid, rate, 0.0), bits, dir_offset, dir_length)

    def check(edges: np.ndarray) -> None:
        edges = np.unique(edges[edges >= 0])
        edges = edges[~checked[edges]]
        if edges.size:
            ok = np.asarray(problem.motion_valid(q[a[edges]], q[b[edges]]), dtype=bool)
            checked[edges] = True
            gone = edges[~ok]
            alive[gone] = False
            for e in gone:  # clear both directions' bits
                d = F + int(fd[e])
                o = D - 1 - d
                graph.edge_bits[a[e], d >> 3] &= np.uint8(~(1 << (d & 7)) & 0xFF)
                graph.edge_bits[b[e], o >> 3] &= np.uint8(~(1 << (o & 7)) & 0xFF)

    s, g = ends
    for _ in range(max_rounds):
        res_ = search(graph, s, g)
        if not res_.found:
            return None
        nodes = np.asarray(res_.path, dtype=np.int64)
        if nodes.size < 2:
            return np.concatenate([problem.start[None], q[nodes], problem.goal[None]])
        u, v = np.minimum(nodes[:-1], nodes[1:]), np.maximum(nodes[:-1], nodes[1:])
        f = off_order[np.searchsorted(fwd_off, v - u, sorter=off_order)]
        path_edges = eid[f, u]
        check(path_edges)
        bad = path_edges[~alive[path_edges]]
        if bad.size == 0:
            return np.concatenate([problem.start[None], q[nodes], problem.goal[None]])
        # an invalid edge means an obstacle nearby: check every edge at its two nodes in one batch
        near = np.unique(np.concatenate([a[bad], b[bad]]))
        below = near[None, :] - fwd_off[:, None]  # the lower nodes of the edges ending at `near`
        check(np.concatenate([eid[:, near].ravel(), eid[np.nonzero(below >= 0)[0], below[below >= 0]]]))
    return False


def _check(fam: Family, table: dict[str, Any], name: str, source: str) -> tuple[Any, dict[str, Any]]:
    """The problem of a drawn table and the check's figures; raises _Reject for an infeasible draw."""
    try:
        problem = problem_from_dict(table, source, default_name=name)
    except ScenarioError as exc:
        if exc.field in ("task.start_deg", "task.goal_deg"):
            raise _Reject("start_invalid" if exc.field == "task.start_deg" else "goal_invalid") from None
        raise FamilyError(fam.source, "", f"a draw gives an unusable scenario: {exc}") from None
    straight = bool(problem.motion_valid(problem.start, problem.goal))
    if fam.fields["task.require_detour"] and straight:
        raise _Reject("straight_motion_valid")
    path = lattice_path(problem, fam.check_resolution_deg, CHECK_ROUNDS)
    if path is None:
        raise _Reject("not_connected")
    if path is False:
        raise _Reject("check_undecided")
    return problem, {"straight_motion_valid": straight, "check_static_cost": float(problem.path_static_cost(path))}


def scenario_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of scenario ``index`` of seed ``seed`` (every draw of that scenario uses it)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def generate_one(fam: Family, seed: int, index: int, label: str | None = None) -> GeneratedScenario:
    """Scenario ``index`` of ``fam`` at ``seed`` (draws until one is feasible; FamilyError after max_attempts)."""
    label = label or fam.name
    name = f"{label}/{index:04d}"
    rng = scenario_rng(seed, index)
    rejections: collections.Counter = collections.Counter()
    for attempt in range(1, fam.max_attempts + 1):
        try:
            table, params = _draw(fam, rng)
            table = {"name": name, "description": "", **table}
            _, figures = _check(fam, table, name, f"{fam.source}#{index}")
        except _Reject as rej:
            rejections[rej.reason] += 1
            continue
        n_obs = params["n_obstacles"]
        table["description"] = (f"family {fam.name}, seed {seed}, #{index}: {params['n_links']} links, payload "
                                f"{params['payload_kg']:g} kg" + (f", {n_obs} obstacles" if n_obs else ""))
        row = {"name": name, "family": fam.name, "seed": int(seed), "index": int(index), "attempts": attempt,
               "rejections": {r: rejections[r] for r in REASONS if rejections[r]}, **params, **figures}
        return GeneratedScenario(name=name, index=index, table=table, params=row, attempts=attempt,
                                 rejections=dict(row["rejections"]))
    why = ", ".join(f"{r.replace('_', ' ')} {rejections[r]}" for r in REASONS if rejections[r])
    hint = {"start_invalid": "limits.torque_fraction too low for the start, or obstacles on it?",
            "goal_invalid": "limits.torque_fraction too low for the goal, or obstacles on it?",
            "not_connected": "limits.torque_fraction too low, or obstacles closing the way?",
            "tip_out_of_reach": "task tip positions out of reach of the arm?",
            "obstacle_on_start_or_goal": "obstacles too large, or placed too close to the ends (obstacles.at)?",
            "check_undecided": "obstacles making the lattice search hard (more rounds needed)?",
            "straight_motion_valid": "task.require_detour with limits or obstacles that never block the "
                                     "straight motion?"}[rejections.most_common(1)[0][0]]
    raise FamilyError(fam.source, "", f"family {fam.name!r}: no feasible draw for scenario {index} (seed {seed}) "
                                      f"in max_attempts = {fam.max_attempts} draws (rejected: {why}); {hint}")


def _generate_chunk(args: tuple[Family, int, list[int], str]) -> list[GeneratedScenario]:
    fam, seed, indices, label = args
    return [generate_one(fam, seed, i, label) for i in indices]


def generate_family(fam: Family | str | Path, count: int, seed: int = 0, label: str | None = None,
                    jobs: int = 1) -> Generation:
    """Scenarios 0..count-1 of a family at ``seed``; ``jobs`` > 1 draws them in worker processes (same result)."""
    if not isinstance(fam, Family):
        fam = load_family(fam)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise FamilyError(fam.source, "count", f"must be a positive integer, got {count!r}")
    label = label or fam.name
    t0 = time.perf_counter()
    idx = list(range(count))
    if jobs <= 1 or count < 2:
        scen = _generate_chunk((fam, seed, idx, label))
    else:
        import concurrent.futures
        import multiprocessing

        chunks = [idx[k::jobs] for k in range(jobs) if idx[k::jobs]]
        with concurrent.futures.ProcessPoolExecutor(len(chunks), mp_context=multiprocessing.get_context("spawn")) as ex:
            parts = list(ex.map(_generate_chunk, [(fam, seed, c, label) for c in chunks]))
        scen = sorted((s for p in parts for s in p), key=lambda s: s.index)
    return Generation(family=fam, label=label, seed=int(seed), scenarios=tuple(scen),
                      seconds=time.perf_counter() - t0)


# ---------------------------------------------------------------- files and the command


def scenario_file_name(name: str) -> str:
    """``clutter-3r/0007`` -> ``clutter-3r-0007.toml``."""
    return name.replace("/", "-") + ".toml"


def write_generation(gen: Generation, out_dir: Path | str) -> list[Path]:
    """Write every scenario as a TOML file and ``parameters.csv`` into ``out_dir``; returns the scenario files."""
    from benchmarks.tables import FAMILY_PARAMS_COLUMNS, write_table

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in gen.scenarios:
        head = (f"generated by liftbench from family {gen.family.name!r} ({Path(gen.family.source).name}), "
                f"seed {gen.seed}, index {s.index}; its parameters are in parameters.csv")
        p = out / scenario_file_name(s.name)
        p.write_text(scenario_to_toml(s.table, comment=head), encoding="utf-8")
        paths.append(p)
    write_table(out / "parameters.csv", FAMILY_PARAMS_COLUMNS, [params_row(s.params) for s in gen.scenarios])
    return paths


def params_row(params: dict[str, Any]) -> dict[str, Any]:
    """A parameters dict as a ``parameters.csv`` row (lists and tables as JSON)."""
    from benchmarks.tables import FAMILY_PARAMS_COLUMNS, canonical_json

    return {k: (canonical_json(v) if isinstance(v, list | dict | tuple) else v)
            for k, v in params.items() if k in FAMILY_PARAMS_COLUMNS}


def generation_record(gen: Generation) -> dict[str, Any]:
    """What a run's meta.json keeps of a generation: the family, seed, draws, every scenario's parameters and
    its TOML table (so that reports need not draw them again)."""
    return {"family": gen.family.name, "label": gen.label, "source": str(Path(gen.family.source).resolve()),
            "count": len(gen.scenarios), "seed": gen.seed, "attempts": gen.attempts, "rejections": gen.rejections,
            "scenarios": [s.params for s in gen.scenarios], "tables": {s.name: s.table for s in gen.scenarios}}


def tables_of(gens: Iterable[Generation]) -> dict[str, dict[str, Any]]:
    """Scenario name -> its TOML table, over generations."""
    return {s.name: s.table for g in gens for s in g.scenarios}


def cmd_generate(args: Any) -> int:
    """``liftbench generate FAMILY --count N --seed S --out DIR [--jobs J]``."""
    gen = generate_family(load_family(args.family), int(args.count), int(args.seed), jobs=int(args.jobs or 1))
    paths = write_generation(gen, args.out)
    print(f"{gen.summary()}, in {gen.seconds:.1f} s")
    print(f"wrote {len(paths)} scenario files and parameters.csv to {args.out}")
    return 0



"""Scenario files (TOML, degrees and named units) -> :class:`planners.problem.Problem` (SI, radians).

A bad file raises :class:`ScenarioError` whose message names the file, the field and
the reason. The schema is documented in the README; ``SCHEMA`` below is its source.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from dynamics.arm import PlanarArm
from planners.problem import DEFAULT_COST_STEP_RAD, DEFAULT_MOTION_RESOLUTION_RAD, Problem
from planners.problem.obstacles import Box, Circle, Floor

SCENARIO_DIR = Path(__file__).parent / "scenarios"


class ScenarioError(LiftbenchError, ValueError):
    """A scenario file or name that cannot be turned into a problem."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source, self.field, self.reason = source, field, reason
        where = f"{source}: " if source else ""
        super().__init__(f"{where}field '{field}': {reason}" if field else f"{where}{reason}")


@dataclass(frozen=True)
class Field:
    kind: str  # "str", "float", "list" (one float per joint), "list2" (a point), "lists"
    required: bool = False
    positive: bool = False
    nonneg: bool = False
    doc: str = ""


# section -> key -> Field. `None` section key = top level.
SCHEMA: dict[str, dict[str, Field]] = {
    "": {
        "name": Field("str", doc="scenario name (defaults to the file name)"),
        "description": Field("str", doc="one line for tables"),
    },
    "arm": {
        "lengths_m": Field("list", True, positive=True, doc="link lengths, m (n entries; n = number of links)"),
        "masses_kg": Field("list", True, positive=True, doc="link masses, kg (n)"),
        "payload_kg": Field("float", nonneg=True, doc="point payload at the tip, kg (default 0)"),
        "gravity_mps2": Field("float", nonneg=True, doc="gravity, m/s^2 (default 9.81)"),
        "link_radius_m": Field("float", nonneg=True, doc="half-thickness of the links for collision, m (default 0)"),
    },
    "limits": {
        "joint_min_deg": Field("list", True, doc="lower joint bounds, deg (n)"),
        "joint_max_deg": Field("list", True, doc="upper joint bounds, deg (n)"),
        "torque_max_Nm": Field("list", True, positive=True, doc="joint torque limits, N·m (n)"),
        "velocity_max_radps": Field("list", positive=True, doc="joint speed limits, rad/s (n), optional"),
        "acceleration_max_radps2": Field("list", positive=True,
                                         doc="joint acceleration limits, rad/s^2 (n), optional"),
        "motion_resolution_deg": Field("float", positive=True, doc="sampling step of dense motion measurements, deg "
                                       "(def. 1; validity is certified, not sampled)"),
    },
    "task": {
        "start_deg": Field("list", True, doc="start configuration, deg (n)"),
        "goal_deg": Field("list", True, doc="goal configuration, deg (n)"),
        "duration_s": Field("float", positive=True, doc="duration T of time-based objectives, s (default 2)"),
    },
    "objective": {
        "torque_weight": Field("list", nonneg=True, doc="per-joint weights W of ||W tau||^2 (default 1)"),
        "length_weight": Field("float", nonneg=True, doc="weight on joint-space arc length, (N·m)^2 (default 0)"),
    },
}
OBSTACLE_SCHEMA: dict[str, dict[str, Field]] = {
    "circle": {"center_m": Field("list2", True), "radius_m": Field("float", True, positive=True)},
    "box": {"min_m": Field("list2", True), "max_m": Field("list2", True)},
    "floor": {"height_m": Field("float", True)},
}


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError(str(p), "", "no such file")
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return shipped
    raise ScenarioError(
        "", "", f"unknown scenario {str(name_or_path)!r}; shipped scenarios: {', '.join(list_scenarios())}"
    )


def read_scenario(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """The raw TOML table of a scenario and its source path."""
    path = scenario_path(name_or_path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh), str(path)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"not valid TOML: {exc}") from None


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Problem:
    """Load a shipped scenario by name, or a TOML file by path, as a :class:`Problem`.

    Args:
        name_or_path: e.g. ``"thesis-lift"`` or ``"my/scenario.toml"``.
        overrides: field values to change before validation, by dotted name
            (``"arm.payload_kg"``) or, where unambiguous, bare name (``"payload_kg"``);
            this is how sweeps vary a scenario.
    """
    raw, source = read_scenario(name_or_path)
    if overrides:
        raw = apply_overrides(raw, overrides, source)
    return problem_from_dict(raw, source, default_name=Path(source).stem)


def resolve_field(key: str, source: str = "") -> tuple[str, str]:
    """(section, key) of a dotted or bare scenario field name; error lists the valid ones."""
    if "." in key:
        sec, name = key.split(".", 1)
        if sec in SCHEMA and name in SCHEMA[sec]:
            return sec, name
    else:
        hits = [(s, key) for s, fields in SCHEMA.items() if key in fields]
        if len(hits) == 1:
            return hits[0]
    valid = [f"{s}.{k}" if s else k for s, fs in SCHEMA.items() for k in fs]
    raise ScenarioError(source, key, f"unknown scenario field; valid fields: {', '.join(valid)}")


def apply_overrides(raw: dict[str, Any], overrides: dict[str, Any], source: str = "") -> dict[str, Any]:
    out = copy.deepcopy(raw)
    for key, value in overrides.items():
        sec, name = resolve_field(key, source)
        (out if not sec else out.setdefault(sec, {}))[name] = value
    return out


def problem_from_dict(raw: dict[str, Any], source: str = "", default_name: str = "scenario") -> Problem:
    """Validate a raw scenario table and build the problem (raises :class:`ScenarioError`)."""
    err = _Checker(source)
    for key in raw:
        if key == "obstacles":
            continue
        if key in SCHEMA and key != "":
            if not isinstance(raw[key], dict):
                err.fail(key, "must be a table ([section])")
            continue
        if key not in SCHEMA[""]:
            err.unknown(key, [k for k in SCHEMA if k] + ["obstacles", *SCHEMA[""]])
    vals: dict[str, dict[str, Any]] = {}
    for sec, fields in SCHEMA.items():
        table = raw if sec == "" else raw.get(sec, {})
        if sec and sec not in raw and any(f.required for f in fields.values()):
            err.fail(sec, "missing section")
        for key in table:
            if sec and key not in fields:
                err.unknown(f"{sec}.{key}", [f"{sec}.{k}" for k in fields])
        vals[sec] = {k: table.get(k) for k in fields}

    lengths = err.number_list("arm.lengths_m", vals["arm"]["lengths_m"], None, SCHEMA["arm"]["lengths_m"])
    n = len(lengths)
    if n < 1:
        err.fail("arm.lengths_m", "needs at least one link")
    for sec, fields in SCHEMA.items():
        for key, spec in fields.items():
            name = f"{sec}.{key}" if sec else key
            v = vals[sec][key]
            if v is None:
                if spec.required:
                    err.fail(name, "missing (required)")
                continue
            if spec.kind == "list":
                vals[sec][key] = err.number_list(name, v, n, spec)
            elif spec.kind == "float":
                vals[sec][key] = err.number(name, v, spec)
            elif spec.kind == "str" and not isinstance(v, str):
                err.fail(name, f"must be a string, got {v!r}")

    arm_v, lim, task, obj = vals["arm"], vals["limits"], vals["task"], vals["objective"]
    arm = PlanarArm(
        lengths, arm_v["masses_kg"], arm_v["payload_kg"] or 0.0,
        9.81 if arm_v["gravity_mps2"] is None else arm_v["gravity_mps2"],
    )
    q_min, q_max = np.deg2rad(lim["joint_min_deg"]), np.deg2rad(lim["joint_max_deg"])
    for j in range(n):
        if q_min[j] >= q_max[j]:
            err.fail("limits.joint_min_deg", f"joint {j + 1}: min {lim['joint_min_deg'][j]} deg is not below "
                                             f"max {lim['joint_max_deg'][j]} deg")
    obstacles = _obstacles(raw.get("obstacles", []), err)
    mres = lim["motion_resolution_deg"]
    problem = Problem(
        arm=arm, q_min=q_min, q_max=q_max, tau_max=np.asarray(lim["torque_max_Nm"]),
        start=np.deg2rad(task["start_deg"]), goal=np.deg2rad(task["goal_deg"]),
        qd_max=None if lim["velocity_max_radps"] is None else np.asarray(lim["velocity_max_radps"]),
        qdd_max=None if lim["acceleration_max_radps2"] is None else np.asarray(lim["acceleration_max_radps2"]),
        obstacles=obstacles, link_radius_m=arm_v["link_radius_m"] or 0.0,
        duration_s=task["duration_s"] or 2.0,
        torque_weight=None if obj["torque_weight"] is None else np.asarray(obj["torque_weight"]),
        length_weight=obj["length_weight"] or 0.0,
        motion_resolution_rad=DEFAULT_MOTION_RESOLUTION_RAD if mres is None else float(np.deg2rad(mres)),
        cost_step_rad=DEFAULT_COST_STEP_RAD,
        name=vals[""]["name"] or default_name, description=vals[""]["description"] or "", source=source,
    )
    for which in ("start", "goal"):
        reason = problem.invalid_reason(getattr(problem, which))
        if reason:
            err.fail(f"task.{which}_deg", f"{which} configuration is invalid: {reason}")
    return problem


def _obstacles(items: Any, err: _Checker) -> tuple:
    if not isinstance(items, list):
        err.fail("obstacles", "must be an array of tables ([[obstacles]])")
    out = []
    for i, item in enumerate(items):
        where = f"obstacles[{i}]"
        if not isinstance(item, dict):
            err.fail(where, "must be a table")
        kind = item.get("kind")
        if kind not in OBSTACLE_SCHEMA:
            err.fail(f"{where}.kind", f"must be one of {', '.join(OBSTACLE_SCHEMA)}, got {kind!r}")
        fields = OBSTACLE_SCHEMA[kind]
        for key in item:
            if key != "kind" and key not in fields:
                err.unknown(f"{where}.{key}", [f"{where}.{k}" for k in ("kind", *fields)])
        v = {}
        for key, spec in fields.items():
            if key not in item:
                err.fail(f"{where}.{key}", "missing (required)")
            if spec.kind == "list2":
                v[key] = tuple(err.number_list(f"{where}.{key}", item[key], 2, spec))
            else:
                v[key] = err.number(f"{where}.{key}", item[key], spec)
        if kind == "circle":
            out.append(Circle(v["center_m"], v["radius_m"]))
        elif kind == "box":
            if not (v["min_m"][0] < v["max_m"][0] and v["min_m"][1] < v["max_m"][1]):
                err.fail(f"{where}.max_m", f"must exceed min_m in x and y, got min {v['min_m']} max {v['max_m']}")
            out.append(Box(v["min_m"], v["max_m"]))
        else:
            out.append(Floor(v["height_m"]))
    return tuple(out)


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, reason: str):
        raise ScenarioError(self.source, field, reason)

    def unknown(self, field: str, valid: list[str]):
        self.fail(field, f"unknown key; valid keys here: {', '.join(valid)}")

    def number(self, field: str, v: Any, spec: Field) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(field, f"must be a number, got {v!r}")
        v = float(v)
        if not np.isfinite(v):
            self.fail(field, f"must be finite, got {v}")
        if spec.positive and v <= 0:
            self.fail(field, f"must be positive, got {v:g}")
        if spec.nonneg and v < 0:
            self.fail(field, f"must be >= 0, got {v:g}")
        return v

    def number_list(self, field: str, v: Any, n: int | None, spec: Field) -> list[float]:
        if not isinstance(v, list):
            self.fail(field, f"must be a list of numbers, got {v!r}")
        if n is not None and len(v) != n:
            what = "coordinates (x, y)" if spec.kind == "list2" else "entries, one per joint"
            self.fail(field, f"must have {n} {what}, got {len(v)}")
        out = []
        for i, x in enumerate(v):
            out.append(self.number(f"{field}[{i}]", x, spec))
        return out


def scenario_to_toml(raw: dict[str, Any], comment: str = "") -> str:
    """A scenario table (as :func:`read_scenario` returns it) as TOML text that reads back equal.

    Top-level strings first, then the sections of :data:`SCHEMA` in order, then
    ``[[obstacles]]``; values are strings, numbers, booleans or lists of numbers.
    """
    def value(v: Any) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return repr(v) if np.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} as a scenario value")

    lines = [f"# {line}" for line in comment.splitlines()]
    for key, v in raw.items():
        if key not in SCHEMA and key != "obstacles":
            lines.append(f"{key} = {value(v)}")
    for sec in (s for s in SCHEMA if s and s in raw):
        lines += ["", f"[{sec}]"] + [f"{k} = {value(v)}" for k, v in raw[sec].items()]
    for ob in raw.get("obstacles", []):
        lines += ["", "[[obstacles]]"] + [f"{k} = {value(v)}" for k, v in ob.items()]
    return "\n".join(lines) + "\n"

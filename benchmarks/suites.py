"""Benchmark suites: which scenarios, planners, seeds and sweeps a ``liftbench run`` covers.

A suite is a TOML file; the shipped ones are in ``benchmarks/suites/`` (``liftbench list``
shows them; ``liftbench run NAME`` or ``liftbench run path/to/suite.toml`` runs one).

Format::

    name = "my-suite"             # optional, default: the file name
    description = "one line"      # optional, shown by `liftbench list`
    scenarios = ["two-link", "shelf", "my/scenario.toml"]
                                  # shipped names or TOML paths (relative to this file);
                                  # default: every shipped scenario (none when `families` is given)
    families = [{ family = "shelf-3r", count = 50, seed = 0 }]
                                  # optional: scenarios generated from families (benchmarks.families),
                                  # beside or instead of `scenarios`: family = shipped name or TOML path,
                                  # count >= 1, seed >= 0 (default 0), label (default the family name);
                                  # the scenarios are named <label>/<index>, e.g. "shelf-3r/0007", their
                                  # parameters go to meta.json, and --resume regenerates the same ones
    seeds = 3                     # N -> seeds 0..N-1, or an explicit list [0, 7, 42]; default 1
    time_limit_s = 20             # planner time budget per run, s (default 30)
    max_iterations = 2000         # optional: iteration cap per run (Budget.max_iterations; planner-defined:
                                  # OMPL iterations, lattice expansions, Ipopt iterations); refused for a
                                  # planner that cannot honour it. A seeded run that stops on it gives
                                  # the same path on any machine; one that stops on time does not
    grace_s = 10                  # a run still going at time_limit_s + grace_s is killed -> timeout (default 10)
    memory_limit_MB = 4000        # address-space limit of the worker process during planning
                                  # (RLIMIT_AS; the worker's libraries already map ~0.8 GB) ->
                                  # memory_exceeded (default 4000; 0 = no limit)
    eval_timeout_s = 120          # limit on the evaluator per run, s (default 120)
    optima = true                 # estimate each problem's continuous optimum into optima.csv when the
                                  # run ends (default true; 10-60 s per problem, so a suite of many
                                  # generated problems may turn it off)
    plugins = ["my_planners"]     # optional: modules imported (here and in every worker) so that
                                  # they register planners; see also LIFTBENCH_PLUGINS below

    [[planners]]                  # one table per planner entry; a planner may appear several times
    label = "dijkstra@5deg"       # unique name of the entry in tables (default: the planner name)
    planner = "dijkstra"          # registered planner name (`liftbench list`)
    options = { resolution_deg = 5 }   # the planner's options (checked against its Options)
    time_limit_s = 10             # optional: overrides the suite's value for this entry
    max_iterations = 5000         # optional: overrides the suite's value for this entry
    seeds = 1                     # optional: overrides the suite's seeds for this entry
    scenarios = ["two-link"]      # optional: run this entry only on these suite scenarios
    optional = true               # optional: skip the entry (with a note) if the planner is not
                                  # installed, instead of refusing the suite

    [sweep]                       # optional; the runs cover the Cartesian product of all fields
    payload_kg = [0, 5, 10, 15]   # a scenario field (bare or dotted, e.g. "arm.payload_kg") applies
                                  # to every run
    resolution_deg = [10, 5, 3]   # a planner option applies to the entries whose planner has it;
                                  # the other entries run once per scenario point

Without any ``[[planners]]`` table a suite runs every registered planner with its defaults.
On the command line, ``--scenarios``, ``--planners`` (labels or planner names), ``--seeds``,
``--time-limit`` and ``--max-iterations`` override the file (:func:`with_overrides`). A label
that names its budget (``rrtstar@5s``, ``rrtstar@2000it``) is rewritten to the budget the run
has when an override changes it (``rrtstar@3s`` under ``--time-limit 3``), so a table never
shows a budget the run did not have.

One run = (scenario, planner entry, seed, sweep point); it is identified by a run id made
from those four (:func:`make_run_id`), which ``--resume`` uses to skip finished runs. A
suite is validated completely before anything runs: every scenario is loaded with every
sweep point and every planner is built with its options, so a typo fails at once with a
message naming the file, the field and the valid choices.

Plugins: the environment variable ``LIFTBENCH_PLUGINS`` (comma-separated module names, which
must be importable, e.g. via ``PYTHONPATH``) is read by the runner and its workers, as is a
suite's ``plugins`` list; each module registers its planners with
``planners.base.register_planner``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import itertools
import json
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.errors import SuiteError
from benchmarks.scenarios import (
    ScenarioError,
    apply_overrides,
    list_scenarios,
    problem_from_dict,
    read_scenario,
    resolve_field,
)
from benchmarks.tables import canonical_json
from planners.base import PlannerError, available_planners, get_planner, planner_class

SUITE_DIR = Path(__file__).parent / "suites"
PLUGINS_ENV = "LIFTBENCH_PLUGINS"

DEFAULTS: dict[str, Any] = {
    "seeds": 1,
    "time_limit_s": 30.0,
    "grace_s": 10.0,
    "memory_limit_MB": 4000.0,
    "eval_timeout_s": 120.0,
}
TOP_KEYS = ("name", "description", "scenarios", "families", "seeds", "time_limit_s", "max_iterations", "grace_s",
            "memory_limit_MB", "eval_timeout_s", "optima", "plugins", "planners", "sweep")
ENTRY_KEYS = ("label", "planner", "options", "time_limit_s", "max_iterations", "seeds", "scenarios", "optional")
FAMILY_KEYS = ("family", "count", "seed", "label")


def suite_error(source: str, field: str, reason: str) -> SuiteError:
    where = f"{source}: " if source else ""
    return SuiteError(f"{where}field '{field}': {reason}" if field else f"{where}{reason}")


# ---------------------------------------------------------------- plugins


def plugin_modules(extra: tuple[str, ...] | list[str] = ()) -> list[str]:
    """Module names from ``LIFTBENCH_PLUGINS`` followed by ``extra`` (order kept, no repeats)."""
    names = [m.strip() for m in os.environ.get(PLUGINS_ENV, "").split(",") if m.strip()]
    for m in extra:
        if m not in names:
            names.append(m)
    return names


def load_plugins(extra: tuple[str, ...] | list[str] = (), source: str = "") -> list[str]:
    """Import the plugin modules (they register planners); a failing import names the module."""
    names = plugin_modules(extra)
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as exc:
            where = source or PLUGINS_ENV
            raise SuiteError(f"{where}: plugin module {name!r} cannot be imported: "
                             f"{type(exc).__name__}: {exc}") from exc
    return names


# ---------------------------------------------------------------- data


@dataclass(frozen=True)
class PlannerEntry:
    """One planner entry of a suite (after defaults are applied).

    Attributes:
        label: unique name in tables.
        planner: registered planner name.
        options: options given in the suite (the planner's defaults fill the rest).
        time_limit_s: planner budget per run, s.
        seeds: the seeds this entry runs.
        scenarios: scenario names this entry runs on (all suite scenarios by default).
        max_iterations: iteration cap per run (``Budget.max_iterations``), None for none.
    """

    label: str
    planner: str
    options: dict[str, Any]
    time_limit_s: float
    seeds: tuple[int, ...]
    scenarios: tuple[str, ...]
    max_iterations: int | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {"label": self.label, "planner": self.planner, "options": dict(self.options),
             "time_limit_s": self.time_limit_s, "seeds": list(self.seeds), "scenarios": list(self.scenarios)}
        if self.max_iterations is not None:  # absent when unset: older suites keep their identity
            d["max_iterations"] = self.max_iterations
        return d


@dataclass(frozen=True)
class RunSpec:
    """One run of an expanded suite: everything a worker needs, as plain data.

    Attributes:
        index: position in the expanded suite.
        run_id: see :func:`make_run_id`.
        scenario: scenario name; ``scenario_raw`` / ``scenario_source`` are its TOML
            table and file, so a remote worker needs no file.
        sweep: the sweep values of this run (field -> value), scenario and option fields.
        scenario_overrides / option_overrides: the same values split by where they go.
        options: the entry's options with the option overrides applied.
    """

    index: int
    run_id: str
    suite: str
    scenario: str
    scenario_source: str
    scenario_raw: dict[str, Any]
    label: str
    planner: str
    options: dict[str, Any]
    seed: int
    sweep: dict[str, Any]
    scenario_overrides: dict[str, Any]
    time_limit_s: float
    grace_s: float
    memory_limit_MB: float
    eval_timeout_s: float
    plugins: tuple[str, ...] = ()
    max_iterations: int | None = None
    family: str = ""

    def task(self) -> dict[str, Any]:
        """The picklable dict sent to a worker."""
        return dataclasses.asdict(self)

    def brief(self) -> dict[str, Any]:
        """The identifying fields (for meta.json)."""
        out = {"index": self.index, "run_id": self.run_id, "scenario": self.scenario, "label": self.label,
               "seed": self.seed, "sweep": self.sweep}
        if self.family:
            out["family"] = self.family
        return out


@dataclass(frozen=True)
class Suite:
    """A validated suite (see the module docstring for the file format)."""

    name: str
    description: str
    source: str
    scenarios: tuple[str, ...]
    scenario_files: dict[str, str]
    seeds: tuple[int, ...]
    time_limit_s: float
    grace_s: float
    memory_limit_MB: float
    eval_timeout_s: float
    planners: tuple[PlannerEntry, ...]
    sweep: dict[str, list[Any]] = field(default_factory=dict)
    plugins: tuple[str, ...] = ()
    skipped: tuple[str, ...] = ()
    families: tuple[dict[str, Any], ...] = ()  # generation records (benchmarks.families.generation_record)
    scenario_tables: dict[str, dict[str, Any]] = field(default_factory=dict)  # generated scenario -> table
    scenario_family: dict[str, str] = field(default_factory=dict)  # generated scenario -> family name
    optima: bool = True  # estimate every problem's continuous optimum (optima.csv) when the run ends

    def scenario_table(self, name: str) -> tuple[dict[str, Any], str]:
        """(TOML table, source) of one of the suite's scenarios, generated or from its file."""
        if name in self.scenario_tables:
            return self.scenario_tables[name], generated_source(self, name)
        return read_scenario(self.scenario_files[name])

    def to_dict(self) -> dict[str, Any]:
        """The suite as plain data (written to meta.json; its hash identifies the suite)."""
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "scenarios": list(self.scenarios), "scenario_files": dict(self.scenario_files),
            "seeds": list(self.seeds), "time_limit_s": self.time_limit_s, "grace_s": self.grace_s,
            "memory_limit_MB": self.memory_limit_MB, "eval_timeout_s": self.eval_timeout_s,
            "planners": [e.to_dict() for e in self.planners], "sweep": {k: list(v) for k, v in self.sweep.items()},
            "plugins": list(self.plugins), "families": [dict(f) for f in self.families],
        } | ({} if self.optima else {"optima": False})  # only when off: older run directories keep their hash

    def identity(self) -> str:
        """Hash of everything that decides which runs exist and how they run (not name/description/source)."""
        d = self.to_dict()
        for k in ("description", "source", "scenario_files"):
            d.pop(k)
        # generated scenarios count by their tables (below), not by the figures of their generation
        d["families"] = [{k: f[k] for k in ("family", "label", "count", "seed")} for f in self.families]
        if not d["families"]:
            d.pop("families")
        # the scenarios' content, not where their files are: an edited scenario is another suite
        d["scenario_tables"] = {s: self.scenario_table(s)[0] for s in self.scenarios}
        return hashlib.sha256(canonical_json(d).encode()).hexdigest()[:16]

    def expand(self) -> list[RunSpec]:
        """Every run, in the canonical order: scenario, scenario sweep point, entry, option point, seed."""
        return expand_suite(self)


# ---------------------------------------------------------------- loading


def list_suites() -> list[tuple[str, str]]:
    """(name, description) of every shipped suite."""
    out = []
    for p in sorted(SUITE_DIR.glob("*.toml")):
        try:
            with open(p, "rb") as fh:
                raw = tomllib.load(fh)
            desc = raw.get("description", "") if isinstance(raw.get("description", ""), str) else ""
        except (OSError, tomllib.TOMLDecodeError) as exc:
            desc = f"(unreadable: {exc})"
        out.append((p.stem, desc))
    return out


def suite_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SuiteError(f"{p}: no such suite file")
        return p
    shipped = SUITE_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return shipped
    raise SuiteError(f"unknown suite {str(name_or_path)!r}; shipped suites: "
                     f"{', '.join(n for n, _ in list_suites())} (or give a path to a .toml file)")


def load_suite(name_or_path: str | Path = "default") -> Suite:
    """Read, validate and return a suite by shipped name or path (raises :class:`SuiteError`)."""
    path = suite_path(name_or_path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: not valid TOML: {exc}") from None
    return suite_from_dict(raw, source=str(path), default_name=path.stem)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _seeds(v: Any, source: str, where: str) -> tuple[int, ...]:
    if _is_int(v):
        if v < 1:
            raise suite_error(source, where, f"must be a positive number of seeds, got {v}")
        return tuple(range(v))
    if isinstance(v, list) and v and all(_is_int(s) and s >= 0 for s in v):
        if len(set(v)) != len(v):
            raise suite_error(source, where, f"repeated seed in {v}")
        return tuple(v)
    raise suite_error(source, where, f"must be a positive integer (number of seeds) or a non-empty list of "
                                     f"non-negative integers, got {v!r}")


def _number(v: Any, source: str, where: str, positive: bool = True, allow_zero: bool = False) -> float:
    if not _is_number(v):
        raise suite_error(source, where, f"must be a number, got {v!r}")
    v = float(v)
    if v != v or v in (float("inf"), float("-inf")):
        raise suite_error(source, where, f"must be finite, got {v}")
    if positive and (v < 0 or (v == 0 and not allow_zero)):
        raise suite_error(source, where, f"must be {'>= 0' if allow_zero else 'positive'}, got {v:g}")
    return v


def _str_list(v: Any, source: str, where: str) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(s, str) and s for s in v):
        raise suite_error(source, where, f"must be a list of strings, got {v!r}")
    return list(v)


def suite_from_dict(raw: dict[str, Any], source: str = "", default_name: str = "suite") -> Suite:
    """Validate a raw suite table and build the :class:`Suite` (raises :class:`SuiteError`).

    Relative scenario paths are taken relative to the directory of ``source``.
    """
    for key in raw:
        if key not in TOP_KEYS:
            raise suite_error(source, key, f"unknown key; valid keys: {', '.join(TOP_KEYS)}")
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        raise suite_error(source, "name", f"must be a string of letters, digits, '.', '_' or '-', got {name!r}")
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise suite_error(source, "description", f"must be a string, got {desc!r}")

    plugins = tuple(_str_list(raw.get("plugins", []), source, "plugins"))
    load_plugins(plugins, source=f"{source}: field 'plugins'" if source else "")
    optima = raw.get("optima", True)
    if not isinstance(optima, bool):
        raise suite_error(source, "optima", f"must be true or false, got {optima!r}")

    seeds = _seeds(raw.get("seeds", DEFAULTS["seeds"]), source, "seeds")
    time_limit = _number(raw.get("time_limit_s", DEFAULTS["time_limit_s"]), source, "time_limit_s")
    max_it = _max_iterations(raw["max_iterations"], source, "max_iterations") if "max_iterations" in raw else None
    grace = _number(raw.get("grace_s", DEFAULTS["grace_s"]), source, "grace_s", allow_zero=True)
    mem = _number(raw.get("memory_limit_MB", DEFAULTS["memory_limit_MB"]), source, "memory_limit_MB",
                  allow_zero=True)
    eval_to = _number(raw.get("eval_timeout_s", DEFAULTS["eval_timeout_s"]), source, "eval_timeout_s")

    # scenarios: names -> (source path, raw table)
    base = Path(source).parent if source else Path.cwd()
    gens = _families(raw.get("families", []), source, base)
    scen_items = _str_list(raw.get("scenarios", [] if gens else list_scenarios()), source, "scenarios")
    if not scen_items and not gens:
        raise suite_error(source, "scenarios", "needs at least one scenario (or a family)")
    scen_names: list[str] = []
    scen_files: dict[str, str] = {}
    for i, item in enumerate(scen_items):
        ref: str | Path = item
        if item.endswith(".toml") and not Path(item).is_absolute():
            ref = base / item
        try:
            table, path = read_scenario(ref)
            problem = problem_from_dict(table, path, default_name=Path(path).stem)
        except ScenarioError as exc:
            raise suite_error(source, f"scenarios[{i}]", str(exc)) from None
        if problem.name in scen_files:
            raise suite_error(source, f"scenarios[{i}]", f"scenario {problem.name!r} appears twice")
        scen_names.append(problem.name)
        scen_files[problem.name] = str(Path(path).resolve())
    scen_tables, scen_family, records = _generated(gens, scen_names, source)

    entries_raw = raw.get("planners")
    if entries_raw is None:
        entries_raw = [{"planner": p} for p in available_planners()]
    if not isinstance(entries_raw, list) or not all(isinstance(e, dict) for e in entries_raw):
        raise suite_error(source, "planners", "must be an array of tables ([[planners]])")
    entries: list[PlannerEntry] = []
    skipped: list[str] = []
    for i, e in enumerate(entries_raw):
        entry = _entry(e, i, source, seeds, time_limit, scen_names, max_it, records)
        if entry is None:
            skipped.append(str(e.get("label", e.get("planner"))))
            continue
        if any(x.label == entry.label for x in entries):
            raise suite_error(source, f"planners[{i}].label", f"label {entry.label!r} is used twice; "
                                                               "give each entry its own label")
        entries.append(entry)
    if not entries:
        raise suite_error(source, "planners", "no planner entry (or none available)")

    sweep_raw = raw.get("sweep", {})
    if not isinstance(sweep_raw, dict):
        raise suite_error(source, "sweep", "must be a table ([sweep]) of field = [values]")
    sweep: dict[str, list[Any]] = {}
    for key, values in sweep_raw.items():
        if not isinstance(values, list) or not values:
            raise suite_error(source, f"sweep.{key}", f"must be a non-empty list of values, got {values!r}")
        if len({canonical_json(v) for v in values}) != len(values):
            raise suite_error(source, f"sweep.{key}", f"repeated value in {values}")
        sweep[key] = list(values)

    suite = Suite(name=name, description=desc, source=source, scenarios=tuple(scen_names),
                  scenario_files=scen_files, seeds=seeds, time_limit_s=time_limit, grace_s=grace,
                  memory_limit_MB=mem, eval_timeout_s=eval_to, planners=tuple(entries), sweep=sweep,
                  plugins=plugins, skipped=tuple(skipped), families=tuple(records), scenario_tables=scen_tables,
                  scenario_family=scen_family, optima=optima)
    validate_suite(suite)
    return suite


def _max_iterations(v: Any, source: str, where: str) -> int:
    if not _is_int(v) or v < 1:
        raise suite_error(source, where, f"must be a positive integer (iterations), got {v!r}")
    return int(v)


def max_iterations_refusal(planner: str) -> str | None:
    """Why ``planner`` cannot take an iteration cap (None when it honours ``Budget.max_iterations``)."""
    if planner_class(planner).supports_max_iterations:
        return None
    able = [p for p in available_planners() if planner_class(p).supports_max_iterations]
    return (f"planner {planner!r} cannot honour max_iterations (it stops only on time); planners that can: "
            f"{', '.join(able)}")


def generated_source(suite: Suite, name: str) -> str:
    """The source string of a generated scenario: ``<family file>#<index>``."""
    for rec in suite.families:
        for p in rec["scenarios"]:
            if p["name"] == name:
                return f"{rec['source']}#{p['index']}"
    return name


def _families(items: Any, source: str, base: Path) -> list[Any]:
    """The suite's ``families`` entries, generated (a list of benchmarks.families.Generation)."""
    from benchmarks.families import FamilyError, generate_family, load_family

    if not isinstance(items, list) or not all(isinstance(e, dict) for e in items):
        raise suite_error(source, "families", "must be an array of tables, e.g. "
                                              '[{ family = "shelf-3r", count = 50, seed = 0 }]')
    gens = []
    for i, e in enumerate(items):
        where = f"families[{i}]"
        for key in e:
            if key not in FAMILY_KEYS:
                raise suite_error(source, f"{where}.{key}", f"unknown key; valid keys: {', '.join(FAMILY_KEYS)}")
        for key in ("family", "count"):
            if key not in e:
                raise suite_error(source, f"{where}.{key}", "missing (required)")
        ref = e["family"]
        if not isinstance(ref, str) or not ref:
            raise suite_error(source, f"{where}.family", f"must be a family name or a TOML path, got {ref!r}")
        count, seed = e["count"], e.get("seed", 0)
        if not _is_int(count) or count < 1:
            raise suite_error(source, f"{where}.count", f"must be a positive integer, got {count!r}")
        if not _is_int(seed) or seed < 0:
            raise suite_error(source, f"{where}.seed", f"must be a non-negative integer, got {seed!r}")
        label = e.get("label")
        if label is not None and (not isinstance(label, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*",
                                                                                    label)):
            raise suite_error(source, f"{where}.label", f"must be letters, digits, '.', '_' or '-', got {label!r}")
        if ref.endswith(".toml") and not Path(ref).is_absolute():
            ref = str(base / ref)
        try:
            gens.append(generate_family(load_family(ref), count, seed, label=label))
        except FamilyError as exc:
            raise suite_error(source, where, str(exc)) from None
    return gens


def _generated(gens: list[Any], scen_names: list[str], source: str
               ) -> tuple[dict[str, dict[str, Any]], dict[str, str], list[dict[str, Any]]]:
    """Append the generated scenarios to ``scen_names``; (name -> table, name -> family, meta records)."""
    from benchmarks.families import generation_record

    tables: dict[str, dict[str, Any]] = {}
    family: dict[str, str] = {}
    for i, g in enumerate(gens):
        for sc in g.scenarios:
            if sc.name in scen_names:
                raise suite_error(source, f"families[{i}]", f"scenario {sc.name!r} appears twice; give the entry "
                                                            "its own label")
            scen_names.append(sc.name)
            tables[sc.name] = sc.table
            family[sc.name] = g.family.name
    return tables, family, [to_jsonable_record(generation_record(g)) for g in gens]


def to_jsonable_record(rec: dict[str, Any]) -> dict[str, Any]:
    """A generation record as plain JSON values (as meta.json will hold it)."""
    return json.loads(canonical_json(rec))


def _entry(e: dict[str, Any], i: int, source: str, seeds: tuple[int, ...], time_limit: float,
           scen_names: list[str], max_it: int | None = None,
           records: list[dict[str, Any]] = ()) -> PlannerEntry | None:
    where = f"planners[{i}]"
    for key in e:
        if key not in ENTRY_KEYS:
            raise suite_error(source, f"{where}.{key}", f"unknown key; valid keys: {', '.join(ENTRY_KEYS)}")
    if "planner" not in e:
        raise suite_error(source, f"{where}.planner", "missing (required)")
    pname = e["planner"]
    if not isinstance(pname, str):
        raise suite_error(source, f"{where}.planner", f"must be a string, got {pname!r}")
    optional = e.get("optional", False)
    if not isinstance(optional, bool):
        raise suite_error(source, f"{where}.optional", f"must be true or false, got {optional!r}")
    try:
        planner_class(pname)
    except PlannerError as exc:
        if optional:
            return None
        raise suite_error(source, f"{where}.planner", str(exc)) from None
    label = e.get("label", pname)
    if not isinstance(label, str) or not label.strip() or any(c in label for c in ",\n\r\t"):
        raise suite_error(source, f"{where}.label", f"must be a non-empty string without commas, got {label!r}")
    options = e.get("options", {})
    if not isinstance(options, dict):
        raise suite_error(source, f"{where}.options", f"must be a table of option = value, got {options!r}")
    tl = _number(e["time_limit_s"], source, f"{where}.time_limit_s") if "time_limit_s" in e else time_limit
    es = _seeds(e["seeds"], source, f"{where}.seeds") if "seeds" in e else seeds
    mi = _max_iterations(e["max_iterations"], source, f"{where}.max_iterations") if "max_iterations" in e else max_it
    refusal = max_iterations_refusal(pname) if mi is not None else None
    if refusal:
        raise suite_error(source, f"{where}.max_iterations" if "max_iterations" in e else "max_iterations", refusal)
    scen = scen_names
    if "scenarios" in e:
        scen = _str_list(e["scenarios"], source, f"{where}.scenarios")
        by_label = {r["label"]: [p["name"] for p in r["scenarios"]] for r in records}
        scen = [x for s in scen for x in by_label.get(s, [s])]  # a family label: all of its scenarios
        for s in scen:
            if s not in scen_names:
                raise suite_error(source, f"{where}.scenarios", f"{s!r} is not one of the suite's scenarios "
                                                                f"({', '.join(scen_names)})")
    return PlannerEntry(label=label, planner=pname, options=dict(options), time_limit_s=tl, seeds=es,
                        scenarios=tuple(scen), max_iterations=mi)


# ---------------------------------------------------------------- sweeps and validation


def classify_sweep(suite: Suite) -> tuple[list[str], dict[str, list[str]]]:
    """(scenario sweep fields, label -> planner-option sweep fields that apply to that entry)."""
    src = suite.source
    scen_fields: list[str] = []
    option_fields: dict[str, list[str]] = {e.label: [] for e in suite.planners}
    for key in suite.sweep:
        try:
            resolve_field(key)
            scen_fields.append(key)
            continue
        except ScenarioError as exc:
            scenario_msg = exc.reason
        hit = False
        for e in suite.planners:
            names = {f.name for f in dataclasses.fields(planner_class(e.planner).Options)}
            if key in names:
                if key in e.options:
                    raise suite_error(src, f"sweep.{key}", f"planner entry {e.label!r} also sets option {key!r}; "
                                                           "remove it from the entry or from the sweep")
                option_fields[e.label].append(key)
                hit = True
        if not hit:
            opts = sorted({f.name for e in suite.planners
                           for f in dataclasses.fields(planner_class(e.planner).Options)})
            valid = scenario_msg.split("valid fields: ", 1)[-1]
            raise suite_error(src, f"sweep.{key}", f"neither a scenario field nor an option of the suite's planners; "
                                                   f"scenario fields: {valid}; planner options: {', '.join(opts)}")
    return scen_fields, option_fields


def _product(suite: Suite, fields: list[str]) -> list[dict[str, Any]]:
    return [dict(zip(fields, combo, strict=True)) for combo in itertools.product(*(suite.sweep[f] for f in fields))]


def make_run_id(scenario: str, label: str, seed: int, sweep: dict[str, Any]) -> str:
    """Deterministic run id: readable prefix + a hash of (scenario, label, seed, sweep point)."""
    key = canonical_json([scenario, label, int(seed), sweep])
    digest = hashlib.sha1(key.encode()).hexdigest()[:10]
    safe = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{scenario}.{label}").strip("-")[:60]
    return f"{safe}.s{seed}.{digest}"


def expand_suite(suite: Suite) -> list[RunSpec]:
    scen_fields, option_fields = classify_sweep(suite)
    scen_points = _product(suite, scen_fields)
    runs: list[RunSpec] = []
    raw_tables = {s: suite.scenario_table(s) for s in suite.scenarios}
    for scen in suite.scenarios:
        for spoint in scen_points:
            for e in suite.planners:
                if scen not in e.scenarios:
                    continue
                for opoint in _product(suite, option_fields[e.label]):
                    sweep = {k: {**spoint, **opoint}[k] for k in suite.sweep if k in spoint or k in opoint}
                    for seed in e.seeds:
                        runs.append(RunSpec(
                            index=len(runs), run_id=make_run_id(scen, e.label, seed, sweep), suite=suite.name,
                            scenario=scen, scenario_source=raw_tables[scen][1],
                            scenario_raw=raw_tables[scen][0], label=e.label, planner=e.planner,
                            options={**e.options, **opoint}, seed=seed, sweep=sweep,
                            scenario_overrides=dict(spoint), time_limit_s=e.time_limit_s, grace_s=suite.grace_s,
                            memory_limit_MB=suite.memory_limit_MB, eval_timeout_s=suite.eval_timeout_s,
                            plugins=suite.plugins, max_iterations=e.max_iterations,
                            family=suite.scenario_family.get(scen, ""),
                        ))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):  # cannot happen unless the hash collides
        raise SuiteError(f"{suite.source}: two runs share a run id")
    return runs


def validate_suite(suite: Suite) -> None:
    """Load every scenario at every scenario sweep point and build every planner at every option point."""
    src = suite.source
    scen_fields, option_fields = classify_sweep(suite)
    for scen in suite.scenarios:
        table, path = suite.scenario_table(scen)
        for spoint in _product(suite, scen_fields):
            try:
                problem_from_dict(apply_overrides(table, spoint, path), path, default_name=scen)
            except ScenarioError as exc:
                at = f" at sweep point {canonical_json(spoint)}" if spoint else ""
                what = (f"sweep.{next(iter(spoint))}" if len(spoint) == 1 else "sweep") if spoint else "scenarios"
                raise suite_error(src, what, f"scenario {scen!r}{at}: {exc}") from None
    for i, e in enumerate(suite.planners):
        for opoint in _product(suite, option_fields[e.label]):
            try:
                get_planner(e.planner, **{**e.options, **opoint})
            except PlannerError as exc:
                what = ((f"sweep.{next(iter(opoint))}" if len(opoint) == 1 else "sweep") if opoint
                        else f"planners[{i}].options")
                at = f" (entry {e.label!r} at sweep point {canonical_json(opoint)})" if opoint else ""
                raise suite_error(src, what, f"{exc}{at}") from None


_TIME_TOKEN = re.compile(r"@(\d+(?:\.\d+)?)s(?=$|[-_+,@ (])")
_ITER_TOKEN = re.compile(r"([@+])(\d+)it(?=$|[-_+,@ (])")


def relabel(label: str, time_limit_s: float | None = None, max_iterations: int | None = None) -> str:
    """``label`` with the budget it names (``@5s``, ``@2000it``, ``@5s+2000it``) set to the given one.

    A label that names no budget is returned unchanged; a time budget gains ``+<N>it`` when an
    iteration cap is given and the label names none.
    """
    out = label
    if time_limit_s is not None:
        out = _TIME_TOKEN.sub(lambda m: f"@{time_limit_s:g}s", out)
    if max_iterations is not None:
        if _ITER_TOKEN.search(out):
            out = _ITER_TOKEN.sub(lambda m: f"{m.group(1)}{max_iterations}it", out)
        else:
            m = _TIME_TOKEN.search(out)
            if m:
                out = out[:m.end()] + f"+{max_iterations}it" + out[m.end():]
    return out


def with_overrides(suite: Suite, scenarios: list[str] | None = None, planners: list[str] | None = None,
                   seeds: int | None = None, time_limit_s: float | None = None,
                   max_iterations: int | None = None) -> Suite:
    """The suite with the CLI's ``--scenarios``, ``--planners``, ``--seeds``, ``--time-limit``, ``--max-iterations``.

    ``planners`` items are suite labels or planner names; a registered planner that the
    suite does not have is added with its default options. Labels that name a budget are
    rewritten to the overridden one (:func:`relabel`).
    """
    entries = list(suite.planners)
    scen_names, scen_files = list(suite.scenarios), dict(suite.scenario_files)
    scen_tables = dict(suite.scenario_tables)
    if scenarios is not None:
        scen_names, scen_files, scen_tables = [], {}, {}
        by_label = {r["label"]: [p["name"] for p in r["scenarios"]] for r in suite.families}
        for i, item in enumerate(scenarios):
            generated = [x for x in by_label.get(item, [item]) if x in suite.scenario_tables]
            if generated:  # a generated scenario of the suite, or a family label (all of its scenarios)
                for x in generated:
                    if x not in scen_tables:
                        scen_names.append(x)
                        scen_tables[x] = suite.scenario_tables[x]
                continue
            try:
                table, path = read_scenario(item)
                problem = problem_from_dict(table, path, default_name=Path(path).stem)
            except ScenarioError as exc:
                raise suite_error("--scenarios", "", f"item {i + 1}: {exc}") from None
            if problem.name not in scen_files:
                scen_names.append(problem.name)
                scen_files[problem.name] = str(Path(path).resolve())
        entries = [dataclasses.replace(e, scenarios=tuple(scen_names)) for e in entries]
    if planners is not None:
        chosen: list[PlannerEntry] = []
        for item in planners:
            hits = [e for e in entries if e.label == item] or [e for e in entries if e.planner == item]
            if not hits:
                try:
                    planner_class(item)
                except PlannerError:
                    labels = ", ".join(e.label for e in entries)
                    raise SuiteError(f"--planners: {item!r} is neither a label of suite {suite.name!r} ({labels}) "
                                     f"nor a planner; available planners: "
                                     f"{', '.join(available_planners())}") from None
                hits = [PlannerEntry(label=item, planner=item, options={}, time_limit_s=suite.time_limit_s,
                                     seeds=suite.seeds, scenarios=tuple(scen_names))]
            chosen.extend(h for h in hits if h not in chosen)
        entries = chosen
    new_seeds = suite.seeds
    if seeds is not None:
        if seeds < 1:
            raise SuiteError(f"--seeds must be a positive integer, got {seeds}")
        new_seeds = tuple(range(seeds))
        entries = [dataclasses.replace(e, seeds=new_seeds) for e in entries]
    tl = suite.time_limit_s
    if time_limit_s is not None:
        if not time_limit_s > 0:
            raise SuiteError(f"--time-limit must be positive, got {time_limit_s}")
        tl = float(time_limit_s)
        entries = [dataclasses.replace(e, time_limit_s=tl) for e in entries]
    if max_iterations is not None:
        if not (isinstance(max_iterations, int) and max_iterations >= 1):
            raise SuiteError(f"--max-iterations must be a positive integer, got {max_iterations}")
        for e in entries:
            refusal = max_iterations_refusal(e.planner)
            if refusal:
                raise SuiteError(f"--max-iterations: entry {e.label!r}: {refusal}")
        entries = [dataclasses.replace(e, max_iterations=max_iterations) for e in entries]
    if time_limit_s is not None or max_iterations is not None:
        renamed = [dataclasses.replace(e, label=relabel(e.label, time_limit_s, max_iterations)) for e in entries]
        seen: dict[str, str] = {}
        for old, new in zip(entries, renamed, strict=True):
            if new.label in seen:
                raise SuiteError(f"with the command-line budget, entries {seen[new.label]!r} and {old.label!r} "
                                 f"both become {new.label!r}; pick one with --planners")
            seen[new.label] = old.label
        entries = renamed
    sweep = dict(suite.sweep)
    out = dataclasses.replace(suite, scenarios=tuple(scen_names), scenario_files=scen_files, seeds=new_seeds,
                              time_limit_s=tl, planners=tuple(entries), sweep=sweep, scenario_tables=scen_tables)
    try:
        validate_suite(out)
    except SuiteError as exc:
        raise SuiteError(f"with the command-line overrides: {exc}") from None
    return out


def suite_from_meta(d: dict[str, Any]) -> Suite:
    """Rebuild a suite from its :meth:`Suite.to_dict` (as stored in meta.json); scenarios re-read from files."""
    load_plugins(tuple(d.get("plugins", ())))
    entries = tuple(PlannerEntry(label=e["label"], planner=e["planner"], options=dict(e["options"]),
                                 time_limit_s=float(e["time_limit_s"]), seeds=tuple(e["seeds"]),
                                 scenarios=tuple(e["scenarios"]), max_iterations=e.get("max_iterations"))
                    for e in d["planners"])
    records = list(d.get("families", ()))
    tables, family = regenerate(records)
    names = set(d["scenarios"])
    return Suite(name=d["name"], description=d.get("description", ""), source=d.get("source", ""),
                 scenarios=tuple(d["scenarios"]), scenario_files=dict(d["scenario_files"]), seeds=tuple(d["seeds"]),
                 time_limit_s=float(d["time_limit_s"]), grace_s=float(d["grace_s"]),
                 memory_limit_MB=float(d["memory_limit_MB"]), eval_timeout_s=float(d["eval_timeout_s"]),
                 planners=entries, sweep={k: list(v) for k, v in d.get("sweep", {}).items()},
                 plugins=tuple(d.get("plugins", ())), families=tuple(records),
                 scenario_tables={k: v for k, v in tables.items() if k in names},
                 scenario_family={k: v for k, v in family.items() if k in names},
                 optima=bool(d.get("optima", True)))


def regenerate(records: list[dict[str, Any]]) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """The generated scenarios of meta.json's family records, drawn again (name -> table, name -> family).

    Raises SuiteError when a family no longer gives the recorded scenarios (e.g. its file was edited).
    """
    from benchmarks.families import FamilyError, generate_family, load_family

    tables: dict[str, dict[str, Any]] = {}
    family: dict[str, str] = {}
    for rec in records:
        try:
            gen = generate_family(load_family(rec["source"]), int(rec["count"]), int(rec["seed"]), label=rec["label"])
        except FamilyError as exc:
            raise SuiteError(f"cannot regenerate family {rec['label']!r} of the run: {exc}") from None
        for sc, old in zip(gen.scenarios, rec["scenarios"], strict=True):
            new = json.loads(canonical_json(sc.params))
            diff = sorted(k for k in old if k != "check_static_cost" and old[k] != new.get(k))
            if diff:
                raise SuiteError(f"family {rec['label']!r} ({rec['source']}) no longer gives the recorded scenario "
                                 f"{sc.name!r} (fields {', '.join(diff)} differ): was the family file edited?")
            tables[sc.name] = sc.table
            family[sc.name] = gen.family.name
    return tables, family

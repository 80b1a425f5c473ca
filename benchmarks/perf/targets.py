"""The targets of ``liftbench perf``: one row per target of a section that ran (met / missed, measured, target)."""


from __future__ import annotations

import math
from typing import Any

from benchmarks.perf.common import _fmt
from benchmarks.perf.grid import (
    EXTENDED_RESOLUTION_DEG,
    GRID_SCENARIO,
    LATTICE_CHECK_RES_DEG,
    LATTICE_CHECK_SCENARIO,
    PLAN_1DEG_CASE,
)
from benchmarks.perf.rrt import MOTION_CHECK_SCENARIOS
from benchmarks.perf.suite import SUITE_JOBS


def _find(rows: list[dict], **match: Any) -> dict | None:
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()):
            return r
    return None


def perf_targets(rows: list[dict]) -> list[dict]:
    """The issue's targets, judged on the rows of this run: one row per target of a section that ran.

    Columns: ``case`` (the target), ``measured``, ``op`` (">=" or "<="), ``target``, ``met``
    (True/False, None when the figure was not measured in this run, e.g. with --quick) and
    ``detail``.
    """
    ran = {r.get("section") for r in rows}
    out: list[dict] = []

    def add(section: str, name: str, measured: Any, op: str, target: float, detail: str = "",
            missing: str = "") -> None:
        if section not in ran:
            return
        ok = None
        if measured is not None and isinstance(measured, int | float) and math.isfinite(measured):
            ok = bool(measured >= target) if op == ">=" else bool(measured <= target)
        else:
            measured = None
            detail = missing or "not measured in this run"
        out.append({"section": "targets", "case": name, "measured": measured, "op": op, "target": target,
                    "met": ok, "detail": detail, "of_section": section})

    g2 = f"{GRID_SCENARIO}@2deg"
    g5 = f"{GRID_SCENARIO}@5deg"
    ours2 = _find(rows, section="grid", case=g2, implementation="liftbench-dijkstra") or {}
    ours5 = _find(rows, section="grid", case=g5, implementation="liftbench-dijkstra") or {}
    nx5 = _find(rows, section="grid", case=g5, implementation="networkx") or {}
    md2 = _find(rows, section="grid", case=g2, implementation="liftbench-modified_dijkstra") or {}
    need2 = "needs the 2 deg lattice (not run with --quick)"
    for ref, strict, target in (("scipy-shared", " (strict)", 8.0), ("scipy-dense", "", 5.0)):
        add("grid", f"dijkstra end to end vs {ref} @2deg{strict}", ours2.get(f"speedup_vs_{ref}"), ">=", target,
            f"ours {_fmt(ours2.get('total_time_s'))} s", need2)
    add("grid", "dijkstra edge relaxations per second @2deg (M/s)",
        None if ours2.get("relaxations_per_s") is None else ours2["relaxations_per_s"] / 1e6, ">=", 100.0,
        f"{_fmt(ours2.get('relaxations'))} relaxations in {_fmt(ours2.get('solve_time_s'))} s", need2)
    add("grid", "dijkstra end to end vs networkx @5deg", ours5.get("speedup_vs_networkx"), ">=", 200.0,
        f"ours {_fmt(ours5.get('total_time_s'))} s, networkx {_fmt(nx5.get('total_time_s'))} s",
        nx5.get("status") or "needs the 5 deg lattice (not run with --quick)")
    for ref, strict in (("scipy-shared", " (strict)"), ("scipy-dense", "")):
        add("grid", f"dijkstra peak memory / {ref} @2deg{strict}", ours2.get(f"memory_ratio_vs_{ref}"), "<=", 0.1,
            f"ours {_fmt(ours2.get('peak_mb'))} MB (tracemalloc)", need2)
    p1 = _find(rows, section="grid", case=PLAN_1DEG_CASE) or {}
    ok1 = p1.get("status") == "exact"
    need1 = p1.get("status") or "needs the 1 deg plan (not run with --quick)"
    detail1 = (f"build {_fmt(p1.get('build_time_s'))} s + search {_fmt(p1.get('solve_time_s'))} s, "
               f"{_fmt(p1.get('lattice_nodes'))} nodes, process {_fmt(p1.get('wall_time_s'))} s; "
               f"fastest of the solves {p1.get('solve_times_s', '')}")
    add("grid", "liftbench plan thesis-lift dijkstra @1deg: solve time (s)", p1.get("total_time_s") if ok1 else None,
        "<=", 8.0, detail1, need1)
    add("grid", "liftbench plan thesis-lift dijkstra @1deg: peak RSS of the process (MB)",
        p1.get("peak_rss_mb") if ok1 else None, "<=", 700.0, "VmHWM of the child processes, the largest", need1)
    ext = _find(rows, section="grid", case=f"{GRID_SCENARIO}@{EXTENDED_RESOLUTION_DEG:g}deg",
                implementation="liftbench-dijkstra-extended") or {}
    add("grid", "dijkstra extended stencil / full stencil time, same resolution", ext.get("time_ratio_vs_full"),
        "<=", 3.0, f"{ext.get('case', '')}: {_fmt(ext.get('total_time_s'))} s", ext.get("status") or
        f"needs connectivity='extended' and the {EXTENDED_RESOLUTION_DEG:g} deg lattice (not run with --quick)")
    add("grid", "modified_dijkstra expansions: dijkstra / modified @2deg", md2.get("expansion_ratio_vs_dijkstra"),
        ">=", 10.0, f"gap to dijkstra {_fmt(md2.get('gap_to_dijkstra'))}", need2)

    lc = _find(rows, section="grid", case=f"{LATTICE_CHECK_SCENARIO}@{LATTICE_CHECK_RES_DEG:g}deg:lattice-check",
               implementation="lattice-certified") or {}
    add("grid", f"lattice build @{LATTICE_CHECK_RES_DEG:g}deg on {LATTICE_CHECK_SCENARIO}: certified / sampled check "
        "time", lc.get("ratio_certified_to_sampled"), "<=", 1.2,
        f"certified {_fmt(lc.get('build_time_s'))} s, {_fmt(lc.get('edges_dense_checked'))} edges past the bound",
        need2)
    for r in rows:  # against the continuous optimum, every shipped scenario (perf_optimality)
        if r.get("section") != "grid":
            continue
        impl, case = r.get("implementation"), r.get("case", "")
        if impl == "continuous-optimum":
            add("grid", f"continuous optimum error bar, relative ({case})", r.get("error_bar_rel"), "<=", 0.005,
                f"estimate {_fmt(r.get('cost'))} by {r.get('method')}")
        elif impl == "fast_marching" and case.endswith("@2deg"):
            add("grid", f"fast_marching gap to the continuous optimum ({case})", r.get("gap_to_continuous_optimum"),
                "<=", 0.01, r.get("status") or "")
            add("grid", f"fast_marching time / dijkstra full ({case})", r.get("time_ratio_vs_dijkstra_full"), "<=",
                1.0, f"{_fmt(r.get('total_time_s'))} s")
        elif impl == "dijkstra-extended" and case.endswith("@2deg"):
            add("grid", f"dijkstra extended gap to the continuous optimum ({case})",
                r.get("gap_to_continuous_optimum"), "<=", 0.02, r.get("status") or "")
            add("grid", f"dijkstra extended time / dijkstra full ({case})", r.get("time_ratio_vs_dijkstra_full"), "<=",
                3.0, f"{_fmt(r.get('total_time_s'))} s")

    st = [r for r in rows if r.get("section") == "dynamics" and r.get("case") == "static_torques"
          and r.get("ratio") is not None and math.isfinite(r["ratio"])]
    worst = min(st, key=lambda r: r["ratio"]) if st else {}
    add("dynamics", "batched static_torques vs pinocchio gravity loop (worst batch)", worst.get("ratio"), ">=",
        50.0, ("by batch: " + ", ".join(f"{r['size']:.0e} {r['ratio']:.3g}x" for r in st)) if st else "",
        "pinocchio not installed")

    for config in ("ompl-defaults", "k_nearest=False"):
        for how in ("equal-time", "equal-iterations"):
            r = _find(rows, section="rrt", case=f"{config}:{how}", objective="static") or {}
            add("rrt", f"RRT* torque / path-length iterations/s ({config}, {how})", r.get("ratio_vs_length"), ">=",
                0.5, f"{_fmt(r.get('iterations_per_s'))} it/s, {_fmt(r.get('calls_per_iteration'))} cost calls/it")

    for scen in MOTION_CHECK_SCENARIOS:
        r = _find(rows, section="rrt", case=f"{scen}:motion-check", objective="static",
                  motion_check="certified") or {}
        add("rrt", f"RRT* iterations/s, certified / sampled motion check ({scen})",
            r.get("ratio_certified_to_sampled"), ">=", 0.8,
            f"{_fmt(r.get('iterations_per_s'))} it/s, {_fmt(r.get('motion_checks'))} motion checks")

    from benchmarks.perf.collocation import SCENARIO as COL_SCENARIO
    from benchmarks.perf.collocation import TARGET_N

    case = f"{COL_SCENARIO}:N={TARGET_N}"
    col = _find(rows, section="collocation", case=case, run="cold, expand=on, call 2") or {}
    first = _find(rows, section="collocation", case=case, run="cold, expand=on") or {}
    add("collocation", f"collocation dynamic N={TARGET_N} {COL_SCENARIO}, 2nd call in a process, end to end (s)",
        col.get("total_time_s"), "<=", 0.3,
        f"cpu {_fmt(col.get('cpu_time_s'))} s, {_fmt(col.get('iterations'))} iterations, "
        f"first call {_fmt(first.get('total_time_s'))} s", f"needs N = {TARGET_N} (not run with --quick)")

    gen = _find(rows, section="families", case="generate clutter-3r") or {}
    add("families", "generate 1000 clutter-3r scenarios, feasibility checks included, one core (s)",
        gen.get("time_for_1000_s") if gen.get("count", 0) >= 1000 else None, "<=", 60.0,
        f"{_fmt(gen.get('per_scenario_ms'))} ms per scenario, reference {_fmt(gen.get('reference_s'))} s",
        "needs 1000 scenarios (not run with --quick)")
    st = _find(rows, section="families", case="family statistics") or {}
    add("families", "statistics across problems for 10 000 runs (s)",
        st.get("wall_time_s") if st.get("runs", 0) >= 10_000 else None, "<=", 10.0,
        f"{_fmt(st.get('runs'))} runs", "needs 10 000 runs (not run with --quick)")

    ruler_rows = [r for r in rows if r.get("section") == "ruler" and r.get("time_s") is not None]
    if ruler_rows:
        slow = max(ruler_rows, key=lambda r: r["nlp_time_s"])
        add("ruler", "ruler NLP + dense check time per path, worst shipped path (s)", slow["nlp_time_s"], "<=", 0.3,
            f"{slow['case']}; whole call incl. TOPP-RA {_fmt(slow['time_s'])} s")
        errs = [r for r in ruler_rows if r.get("error") is not None and math.isfinite(r["error"])]
        worst_e = max(errs, key=lambda r: r["error"]) if errs else {}
        add("ruler", "ruler cost error vs a 4x finer grid, worst shipped path", worst_e.get("error"), "<=", 0.005,
            worst_e.get("case", ""))
        add("ruler", "ruler timings unverified (count)", sum(1 for r in ruler_rows if not r.get("verified")), "<=", 0.0)
    s = _find(rows, section="suite") or {}
    add("suite", f"default suite wall time, --jobs {SUITE_JOBS} (s)",
        s.get("wall_time_s") if s.get("status") == "ok" else None, "<=", 300.0,
        f"{_fmt(s.get('runs'))} runs", s.get("status") or "")
    return out


def format_targets(rows: list[dict]) -> str:
    """The targets' summary."""
    lines = ["[targets] ratio against target, this run on this machine"]
    for r in rows:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[r.get("met")]
        lines.append(f"  {verdict:<12} {r['case']:<72} {_fmt(r.get('measured')):>8} {r['op']} {r['target']:g}"
                     + (f"   {r['detail']}" if r.get("detail") else ""))
    return "\n".join(lines)


def targets_markdown(rows: list[dict], machine: str = "") -> str:
    """The targets as a Markdown table (the README's performance table is this file, pasted)."""
    head = f"Measured by `liftbench perf all` on {machine}." if machine else "Measured by `liftbench perf all`."
    lines = [head, "", "| target | measured | target | | detail |", "|---|---:|---:|---|---|"]
    for r in rows:
        if r.get("section") != "targets":
            continue
        verdict = {True: "met", False: "**missed**", None: "not measured"}[r.get("met")]
        detail = str(r.get("detail") or "").replace("|", "/")
        lines.append(f"| {r['case']} | {_fmt(r.get('measured'))} | {r['op']} {r['target']:g} | {verdict} | {detail} |")
    return "\n".join(lines) + "\n"

"""The targets of ``liftbench perf``: one row per target of a section that ran (met / missed, measured, target)."""


from __future__ import annotations

import math
from typing import Any

from benchmarks.perf.common import _fmt
from benchmarks.perf.grid import EXTENDED_RESOLUTION_DEG, GRID_SCENARIO, PLAN_1DEG_CASE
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
               f"{_fmt(p1.get('lattice_nodes'))} nodes, process {_fmt(p1.get('wall_time_s'))} s")
    add("grid", "liftbench plan thesis-lift dijkstra @1deg: solve time (s)", p1.get("total_time_s") if ok1 else None,
        "<=", 8.0, detail1, need1)
    add("grid", "liftbench plan thesis-lift dijkstra @1deg: peak RSS of the process (MB)",
        p1.get("peak_rss_mb") if ok1 else None, "<=", 700.0, "VmHWM of the child process", need1)
    ext = _find(rows, section="grid", case=f"{GRID_SCENARIO}@{EXTENDED_RESOLUTION_DEG:g}deg",
                implementation="liftbench-dijkstra-extended") or {}
    add("grid", "dijkstra extended stencil / full stencil time, same resolution", ext.get("time_ratio_vs_full"),
        "<=", 3.0, f"{ext.get('case', '')}: {_fmt(ext.get('total_time_s'))} s", ext.get("status") or
        f"needs connectivity='extended' and the {EXTENDED_RESOLUTION_DEG:g} deg lattice (not run with --quick)")
    add("grid", "modified_dijkstra expansions: dijkstra / modified @2deg", md2.get("expansion_ratio_vs_dijkstra"),
        ">=", 10.0, f"gap to dijkstra {_fmt(md2.get('gap_to_dijkstra'))}", need2)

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

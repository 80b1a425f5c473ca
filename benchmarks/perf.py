"""``liftbench perf``: speed and memory against reference implementations, printed as ratios.

One function per section, each ``(quick: bool) -> list[dict]`` returning rows that
carry at least ``section`` and ``case``; :data:`SECTIONS` maps a section name to
"module:function", imported on demand so a section whose module or dependency is
missing is reported, not fatal. ``what == "all"`` runs every section in order. Rows go
to the CSV file ``args.out`` (columns: the union of the rows' keys) and, with
``--json``, to stdout.

Section ``grid`` (this module): on the identical 26-neighbour lattice of ``thesis-lift``
at 10, 5, 3 and 2 deg (``--quick``: 10 deg), our ``dijkstra`` end to end (lattice build
+ search, through the planner) against ``scipy.sparse.csgraph.dijkstra`` end to end
(graph build + solve) in two variants:

* ``scipy-dense``: the graph built as a scipy user would, with numpy and the problem's
  own batched functions: node validity and rates, then ``problem.motion_valid`` on every
  pair of valid neighbours, then the CSR matrix and the solve;
* ``scipy-shared``: scipy given our lattice's node and edge data (the same build time
  as ours, so the ratio isolates CSR assembly + solve against our search);

networkx where it finishes within a minute (run in a child process with that limit),
peak traced memory (``tracemalloc``: numpy allocations; scipy's C heap and Python
objects of networkx are partly invisible to it, so its figures are lower bounds),
expansions, and ``astar`` / ``modified_dijkstra`` expansions and gaps against ``dijkstra``.
"""

from __future__ import annotations

import argparse
import csv
import gc
import importlib
import json
import math
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError

# section name -> "module:function" (function(quick: bool) -> list[dict])
SECTIONS: dict[str, str] = {
    "grid": "benchmarks.perf:perf_grid",
    "dynamics": "benchmarks.perf_dynamics:perf_dynamics",
    "collocation": "benchmarks.perf_collocation:perf_collocation",
    "rrt": "benchmarks.perf_rrt:perf_rrt",
    "toppra": "benchmarks.perf_toppra:perf_toppra",
}

GRID_SCENARIO = "thesis-lift"
GRID_RESOLUTIONS_DEG = (10.0, 5.0, 3.0, 2.0)
GRID_QUICK_RESOLUTIONS_DEG = (10.0,)
NETWORKX_LIMIT_S = 60.0


def section_function(name: str) -> Callable[[bool], list[dict]]:
    """The function of a section, imported on demand; LiftbenchError when it is not available."""
    if name not in SECTIONS:
        raise LiftbenchError(f"unknown perf section {name!r}; sections: {', '.join(SECTIONS)}")
    mod, func = SECTIONS[name].split(":")
    try:
        return getattr(importlib.import_module(mod), func)
    except (ImportError, AttributeError) as exc:
        raise LiftbenchError(f"perf section {name!r} is not available ({exc})") from exc


def cmd_perf(args: argparse.Namespace) -> int:
    """``liftbench perf [SECTION|all] [--json] [--quick] [--out FILE]``."""
    what = getattr(args, "what", "all") or "all"
    quick = bool(getattr(args, "quick", False))
    names = list(SECTIONS) if what == "all" else [what]
    rows: list[dict] = []
    skipped: dict[str, str] = {}
    for name in names:
        try:
            fn = section_function(name)
        except LiftbenchError as exc:
            if what != "all":
                raise
            skipped[name] = str(exc)
            continue
        rows.extend(fn(quick))
    out = getattr(args, "out", None)
    if out:
        write_rows(rows, Path(out))
    if getattr(args, "json", False):
        json.dump({"rows": [_jsonable_row(r) for r in rows], "skipped": skipped}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_rows(rows))
        for name, why in skipped.items():
            print(f"(skipped {name}: {why})")
        if out:
            print(f"wrote {out}")
    return 0


def write_rows(rows: list[dict], path: Path) -> None:
    """Rows to CSV; the columns are the union of the rows' keys, in order of first appearance."""
    path.parent.mkdir(parents=True, exist_ok=True)
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: _csv_value(r.get(k)) for k in cols})


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return ""
    if isinstance(v, list | tuple | dict):
        return json.dumps(v)
    return v


def _jsonable_row(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def format_rows(rows: list[dict]) -> str:
    """A readable table per section (the grid section adds its ratios)."""
    lines = []
    for section in dict.fromkeys(r.get("section", "") for r in rows):
        srows = [r for r in rows if r.get("section") == section]
        if section == "grid":
            lines.append(_format_grid(srows))
        else:
            lines.append(f"[{section}]")
            for r in srows:
                lines.append("  " + "  ".join(f"{k}={_fmt(v)}" for k, v in r.items() if k != "section"))
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return "-" if v is None else str(v)


# ----------------------------------------------------------------------------- grid section


def _peak_mb(fn: Callable[[], Any]) -> tuple[Any, float]:
    """Run fn under tracemalloc; (its result, peak traced MB above the start)."""
    gc.collect()
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        out = fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return out, (peak - base) / 2**20


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    gc.collect()
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _ours(problem, res_deg: float, planner: str = "dijkstra", **opts: Any):
    from planners.base import Budget, get_planner

    return get_planner(planner, resolution_deg=res_deg, **opts).plan(problem, Budget(time_limit_s=600))


def _connectors(problem, lat) -> tuple[int, int, float]:
    """Nearest valid nodes and the connector costs, as the planners compute them."""
    from planners.grid_planners import _connect

    e = _connect(problem, lat, None)
    return e.s0, e.g0, e.start_cost + e.goal_cost


def _scipy_shared(problem, res_deg: float) -> dict[str, Any]:
    """Our lattice build, then the CSR matrix of its edges and scipy's Dijkstra."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from planners.lattice import build_lattice

    t0 = time.perf_counter()
    lat = build_lattice(problem, float(np.deg2rad(res_deg)), "full")
    s0, g0, conn = _connectors(problem, lat)
    t1 = time.perf_counter()
    A = _csr_from_lattice(lat, csr_matrix)
    t2 = time.perf_counter()
    dist = dijkstra(A, directed=True, indices=s0)
    t3 = time.perf_counter()
    return {"cost": float(dist[g0]) + conn, "build_time_s": t2 - t0, "lattice_time_s": t1 - t0,
            "solve_time_s": t3 - t2, "edges": int(A.nnz), "nodes": lat.n_nodes}


def _csr_from_lattice(lat, csr_matrix) -> Any:
    rows, cols, w = [], [], []
    D = len(lat.steps)
    for d in range(D):
        v = np.flatnonzero((lat.edge_bits[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1)).astype(np.int32)
        u = (v + lat.dir_offset[d]).astype(np.int32)
        rows.append(v)
        cols.append(u)
        w.append(0.5 * (lat.rate[v] + lat.rate[u]) * lat.dir_length[d])
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    del rows, cols, w
    return csr_matrix((ww, (r, c)), shape=(lat.n_nodes, lat.n_nodes))


def _scipy_dense(problem, res_deg: float) -> dict[str, Any]:
    """The graph as a scipy user would build it: numpy, the problem's batched functions, motion_valid per edge."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from planners.lattice import direction_steps, lattice_shape

    t0 = time.perf_counter()
    delta = float(np.deg2rad(res_deg))
    shape = lattice_shape(problem.q_min, problem.q_max, delta)
    N = int(np.prod(shape))
    grids = np.indices(shape).reshape(len(shape), -1).T
    q = problem.q_min + grids * delta
    del grids
    valid = np.asarray(problem.is_valid(q))
    rate = np.where(valid, problem.static_cost_rate(q), 0.0)
    v3 = valid.reshape(shape)
    idx3 = np.arange(N, dtype=np.int64).reshape(shape)
    steps = direction_steps(len(shape), "full")
    rows, cols, w = [], [], []
    for s in steps[len(steps) // 2:]:  # forward half; both directions are added
        sa = tuple(slice(1, None) if x < 0 else slice(0, m - x) if x > 0 else slice(None)
                   for x, m in zip(s, shape, strict=True))
        sb = tuple(slice(0, m - 1) if x < 0 else slice(1, None) if x > 0 else slice(None)
                   for x, m in zip(s, shape, strict=True))
        both = v3[sa] & v3[sb]
        a = idx3[sa][both]
        b = idx3[sb][both]
        ok = np.empty(a.size, dtype=bool)
        for k in range(0, a.size, 1 << 18):
            ok[k:k + (1 << 18)] = problem.motion_valid(q[a[k:k + (1 << 18)]], q[b[k:k + (1 << 18)]])
        a, b = a[ok], b[ok]
        c = 0.5 * (rate[a] + rate[b]) * delta * float(np.linalg.norm(s))
        rows += [a, b]
        cols += [b, a]
        w += [c, c]
    r, cc, ww = (np.concatenate(x) for x in (rows, cols, w))
    del rows, cols, w
    A = csr_matrix((ww, (r.astype(np.int32), cc.astype(np.int32))), shape=(N, N))
    del r, cc, ww
    # connectors: nearest valid node (the planners' rule), straight segment, trapezoid
    conn = 0.0
    ends = []
    for qe in (problem.start, problem.goal):
        d = np.where(valid, np.linalg.norm(q - qe, axis=1), np.inf)
        i = int(np.argmin(d))
        c2 = problem.static_cost_rate(np.stack([qe, q[i]]))
        conn += 0.5 * (c2[0] + c2[1]) * float(d[i])
        ends.append(i)
    t1 = time.perf_counter()
    dist = dijkstra(A, directed=True, indices=ends[0])
    t2 = time.perf_counter()
    return {"cost": float(dist[ends[1]]) + conn, "build_time_s": t1 - t0, "solve_time_s": t2 - t1,
            "edges": int(A.nnz), "nodes": N}


def networkx_reference(res_deg: float, scenario: str) -> dict[str, Any]:
    """networkx's Dijkstra on our lattice's edges (graph build = our lattice + adding the edges)."""
    import networkx as nx

    from benchmarks.scenarios import load_scenario
    from planners.lattice import build_lattice

    p = load_scenario(scenario)
    t0 = time.perf_counter()
    lat = build_lattice(p, float(np.deg2rad(res_deg)), "full")
    s0, g0, conn = _connectors(p, lat)
    G = nx.Graph()
    D = len(lat.steps)
    for d in range(D // 2, D):
        v = np.flatnonzero((lat.edge_bits[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1))
        u = v + lat.dir_offset[d]
        w = 0.5 * (lat.rate[v] + lat.rate[u]) * lat.dir_length[d]
        G.add_weighted_edges_from(zip(v.tolist(), u.tolist(), w.tolist(), strict=True))
    t1 = time.perf_counter()
    cost = nx.dijkstra_path_length(G, s0, g0)
    t2 = time.perf_counter()
    return {"cost": cost + conn, "build_time_s": t1 - t0, "solve_time_s": t2 - t1}


_NX_CHILD = """
import json, sys
from benchmarks.perf import networkx_reference
print(json.dumps(networkx_reference(float(sys.argv[1]), sys.argv[2])))
"""


def _networkx(res_deg: float, scenario: str, limit_s: float, in_process: bool = False) -> dict[str, Any] | None:
    """networkx on our lattice, in a child process killed after limit_s (None then), or in this one."""
    try:
        import networkx  # noqa: F401
    except ImportError:
        return None
    if in_process:
        return networkx_reference(res_deg, scenario)
    try:
        out = subprocess.run([sys.executable, "-c", _NX_CHILD, str(res_deg), scenario], capture_output=True,
                             text=True, timeout=limit_s, check=True)
    except subprocess.TimeoutExpired:
        return None
    except subprocess.CalledProcessError as exc:
        raise LiftbenchError(f"networkx reference failed: {exc.stderr.strip()[-500:]}") from exc
    return json.loads(out.stdout.strip().splitlines()[-1])


def perf_grid(quick: bool = False) -> list[dict]:
    """Rows of the grid section (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from planners.search_kernel import warmup

    problem = load_scenario(GRID_SCENARIO)
    warm_s = warmup()
    # prime imports and first-call paths of every implementation on a tiny lattice
    _ours(problem, 30.0)
    _scipy_shared(problem, 30.0)
    _scipy_dense(problem, 30.0)
    rows: list[dict] = []
    nx_alive = True
    for res in (GRID_QUICK_RESOLUTIONS_DEG if quick else GRID_RESOLUTIONS_DEG):
        case = f"{GRID_SCENARIO}@{res:g}deg"
        base = {"section": "grid", "case": case, "resolution_deg": res}
        plan, t_ours = _timed(lambda res=res: _ours(problem, res))
        _, m_ours = _peak_mb(lambda res=res: _ours(problem, res))
        st = plan.stats
        ours = {**base, "implementation": "liftbench-dijkstra", "status": plan.status.value,
                "cost": plan.cost, "total_time_s": t_ours, "build_time_s": st.get("build_time_s"),
                "solve_time_s": st.get("search_time_s"), "peak_mb": m_ours,
                "lattice_nodes": st.get("lattice_nodes"), "edges": None, "expanded": st.get("expanded"),
                "warmup_s": warm_s}
        sh, t_sh = _timed(lambda res=res: _scipy_shared(problem, res))
        _, m_sh = _peak_mb(lambda res=res: _scipy_shared(problem, res))
        ours["edges"] = sh["edges"]
        shared = {**base, "implementation": "scipy-shared", "cost": sh["cost"], "total_time_s": t_sh,
                  "build_time_s": sh["build_time_s"], "solve_time_s": sh["solve_time_s"], "peak_mb": m_sh,
                  "lattice_nodes": sh["nodes"], "edges": sh["edges"]}
        de, t_de = _timed(lambda res=res: _scipy_dense(problem, res))
        _, m_de = _peak_mb(lambda res=res: _scipy_dense(problem, res))
        dense = {**base, "implementation": "scipy-dense", "cost": de["cost"], "total_time_s": t_de,
                 "build_time_s": de["build_time_s"], "solve_time_s": de["solve_time_s"], "peak_mb": m_de,
                 "lattice_nodes": de["nodes"], "edges": de["edges"]}
        for ref in (shared, dense):
            ref["cost_rel_diff"] = abs(ref["cost"] - plan.cost) / abs(plan.cost)
            ours[f"speedup_vs_{ref['implementation']}"] = ref["total_time_s"] / t_ours
            ours[f"memory_ratio_vs_{ref['implementation']}"] = m_ours / ref["peak_mb"] if ref["peak_mb"] else None
        ours["search_speedup_vs_scipy_solve"] = (sh["solve_time_s"] + sh["build_time_s"] - sh["lattice_time_s"]) \
            / max(st.get("search_time_s") or 0.0, 1e-12)
        rows += [ours, shared, dense]
        if nx_alive:
            nxr = _networkx(res, GRID_SCENARIO, NETWORKX_LIMIT_S, in_process=quick)
            if nxr is None:
                nx_alive = False
                rows.append({**base, "implementation": "networkx", "status": f"not finished in {NETWORKX_LIMIT_S:g} s"})
            else:
                rows.append({**base, "implementation": "networkx", "cost": nxr["cost"],
                             "total_time_s": nxr["build_time_s"] + nxr["solve_time_s"],
                             "build_time_s": nxr["build_time_s"], "solve_time_s": nxr["solve_time_s"],
                             "cost_rel_diff": abs(nxr["cost"] - plan.cost) / abs(plan.cost)})
                ours["speedup_vs_networkx"] = rows[-1]["total_time_s"] / t_ours
        else:
            rows.append({**base, "implementation": "networkx", "status": "skipped (a coarser lattice did not finish)"})
        for name in ("astar", "modified_dijkstra"):
            p2, t2 = _timed(lambda res=res, name=name: _ours(problem, res, name))
            rows.append({**base, "implementation": f"liftbench-{name}", "status": p2.status.value, "cost": p2.cost,
                         "total_time_s": t2, "build_time_s": p2.stats.get("build_time_s"),
                         "solve_time_s": p2.stats.get("search_time_s"), "expanded": p2.stats.get("expanded"),
                         "expansion_ratio_vs_dijkstra": st["expanded"] / max(p2.stats.get("expanded", 1), 1),
                         "gap_to_dijkstra": p2.cost / plan.cost - 1.0,
                         "corridor_width": p2.stats.get("corridor_width"),
                         "stages": p2.stats.get("stages")})
    return rows


def _format_grid(rows: list[dict]) -> str:
    lines = ["[grid] thesis-lift, 26-neighbour lattice: end to end (build + search / solve)",
             f"  {'case':<20} {'implementation':<28} {'total s':>8} {'build s':>8} {'solve s':>8} "
             f"{'peak MB':>8} {'expanded':>9} {'cost':>12}"]
    for r in rows:
        lines.append(f"  {r['case']:<20} {r['implementation']:<28} {_fmt(r.get('total_time_s')):>8} "
                     f"{_fmt(r.get('build_time_s')):>8} {_fmt(r.get('solve_time_s')):>8} "
                     f"{_fmt(r.get('peak_mb')):>8} {_fmt(r.get('expanded')):>9} {_fmt(r.get('cost')):>12}"
                     + (f"  {r['status']}" if r.get("status") not in (None, "exact") else ""))
    lines.append("  ratios (ours = liftbench-dijkstra):")
    for r in rows:
        if r["implementation"] == "liftbench-dijkstra":
            parts = [f"{k} {_fmt(v)}" for k, v in r.items()
                     if k.startswith(("speedup", "memory_ratio", "search_speedup"))]
            lines.append(f"    {r['case']}: " + ", ".join(parts))
        elif r["implementation"] in ("liftbench-astar", "liftbench-modified_dijkstra"):
            ratio = _fmt(r.get("expansion_ratio_vs_dijkstra"))
            lines.append(f"    {r['case']}: {r['implementation']} expands {ratio}x fewer nodes than dijkstra, "
                         f"gap {_fmt(r.get('gap_to_dijkstra'))}")
    return "\n".join(lines)

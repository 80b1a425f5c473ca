"""Section ``grid`` of ``liftbench perf``: on the identical 26-neighbour lattice of ``thesis-lift``
at 10, 5, 3 and 2 deg (``--quick``: 10 deg), our ``dijkstra`` end to end (lattice build
+ search, through the planner) against ``scipy.sparse.csgraph.dijkstra`` end to end
(graph build + solve) in two variants:

* ``scipy-dense``: the graph built as a scipy user would, with numpy and the problem's
  own batched functions: node validity and rates, then ``problem.motion_valid`` on every
  pair of valid neighbours, then the CSR matrix and the solve;
* ``scipy-shared``: scipy given our lattice's node and edge data (the same build time
  as ours, so the ratio isolates CSR assembly + solve against our search);

Ours and both scipy variants are timed interleaved, best of ``GRID_REPEATS`` (3) each;
networkx where it finishes within a minute (best of ``NETWORKX_REPEATS`` child processes with that limit),
peak traced memory (``tracemalloc``: numpy allocations; scipy's C heap and Python
objects of networkx are partly invisible to it, so its figures are lower bounds),
expansions, edge relaxations per second (ours: edges relaxed by the search / search time;
scipy: every stored edge / solve time, since its Dijkstra settles every reachable node),
and ``astar`` / ``modified_dijkstra`` expansions and gaps against ``dijkstra``. Case
``thesis-lift@1deg plan`` (not with ``--quick``) runs ``liftbench plan thesis-lift --planner
dijkstra --set resolution_deg=1`` in a child process, as a user would, ``PLAN_1DEG_REPEATS`` times,
and reports the fastest plan's solve time (lattice build + search) and the largest peak resident
memory of the children (``VmHWM``: the whole process, imports and libraries included; not
``ru_maxrss``, which on Linux starts from the parent's resident size at fork). Rows of case
``fit`` give the exponent k of total time ~ c * nodes^k per implementation (log-log least
squares over the resolutions it finished).

Rows of case ``shelf@2deg:lattice-check`` (``--quick``: 10 deg) time the lattice build on
``shelf`` with the edges the Lipschitz bound leaves checked by the certified motion check
(``problem.motion_valid``, what the planners use) and, in the same run, by the old 1-degree
sampled check (:func:`planners.problem.motion.sampled_motion_valid_reference`, a reference only),
alternating, best of ``LATTICE_CHECK_REPEATS``; ``ratio_certified_to_sampled`` is the target's figure.
"""


from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from benchmarks.perf.common import _fmt, _peak_mb, _timed

GRID_SCENARIO = "thesis-lift"
GRID_RESOLUTIONS_DEG = (10.0, 5.0, 3.0, 2.0)
GRID_QUICK_RESOLUTIONS_DEG = (10.0,)
NETWORKX_LIMIT_S = 60.0
NETWORKX_REPEATS = 2  # child processes; the fastest is the reference
LATTICE_CHECK_SCENARIO = "shelf"
LATTICE_CHECK_RES_DEG = 2.0
LATTICE_CHECK_QUICK_RES_DEG = 10.0
LATTICE_CHECK_REPEATS = 2
GRID_REPEATS = 3


def _interleaved_best(fns: list, repeats: int, min_time_s: float = 0.0,
                      max_rounds: int = 200) -> list[tuple[Any, float]]:
    """Run the functions in rounds, interleaved (f1 f2 f3 f1 f2 f3 ...): ``repeats`` rounds, and more (up to
    ``max_rounds``) until each has run ``min_time_s`` in all, so that calls of milliseconds get as many
    samples of the machine's phases as calls of seconds get time. Returns (result, seconds) of each one's
    fastest run, so that figures read from the result (a plan's search time, its relaxations per second)
    belong to the run whose time is reported."""
    best = [(None, math.inf) for _ in fns]
    total = [0.0] * len(fns)
    rounds = 0
    while rounds < repeats or (min(total) < min_time_s and rounds < max_rounds):
        for i, fn in enumerate(fns):
            out, t = _timed(fn)
            total[i] += t
            if t < best[i][1]:
                best[i] = (out, t)
        rounds += 1
    return best


def _ours(problem, res_deg: float, planner: str = "dijkstra", **opts: Any):
    from planners.base import Budget, get_planner

    return get_planner(planner, resolution_deg=res_deg, **opts).plan(problem, Budget(time_limit_s=600))


def _connectors(problem, lat) -> Any:
    """The start and goal connectors (nodes and costs), as the planners compute them."""
    from planners.grid.grid_planners import _connect

    return _connect(problem, lat, None)


def _scipy_shared(problem, res_deg: float) -> dict[str, Any]:
    """Our lattice build, then the CSR matrix of its edges and scipy's Dijkstra."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from planners.grid.lattice import build_lattice

    t0 = time.perf_counter()
    lat = build_lattice(problem, float(np.deg2rad(res_deg)), "full")
    ends = _connectors(problem, lat)
    t1 = time.perf_counter()
    A = _csr_from_lattice(lat, csr_matrix, ends)
    t2 = time.perf_counter()
    N = lat.n_nodes
    dist = dijkstra(A, directed=True, indices=N)  # from the virtual source to the virtual goal
    t3 = time.perf_counter()
    return {"cost": float(dist[N + 1]), "build_time_s": t2 - t0, "lattice_time_s": t1 - t0,
            "solve_time_s": t3 - t2, "edges": int(A.nnz), "nodes": N}


def _csr_from_lattice(lat, csr_matrix, ends: Any) -> Any:
    """The lattice's edges as a CSR matrix, plus a virtual source N joined to the start connectors'
    nodes and a virtual goal N + 1 joined from the goal connectors' nodes, at the connectors' costs."""
    N = lat.n_nodes
    rows = [np.full(ends.starts.size, N, np.int32), ends.goals.astype(np.int32)]
    cols = [ends.starts.astype(np.int32), np.full(ends.goals.size, N + 1, np.int32)]
    w = [ends.start_costs, ends.goal_costs]
    D = len(lat.steps)
    for d in range(D):
        v = np.flatnonzero((lat.edge_bits[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1)).astype(np.int32)
        u = (v + lat.dir_offset[d]).astype(np.int32)
        rows.append(v)
        cols.append(u)
        w.append(0.5 * (lat.rate[v] + lat.rate[u]) * lat.dir_length[d])
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    del rows, cols, w
    return csr_matrix((ww, (r, c)), shape=(N + 2, N + 2))


def _scipy_dense(problem, res_deg: float) -> dict[str, Any]:
    """The graph as a scipy user would build it: numpy, the problem's batched functions, motion_valid per edge."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from planners.grid.lattice import direction_steps, lattice_shape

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
    # connectors (the planners' rule): a virtual source N and goal N + 1 joined to every valid node of
    # the 3^n block around the node nearest to the start / goal whose straight segment is valid
    # (else to the nearest valid node), at the trapezoid cost
    coords = np.stack(np.unravel_index(np.arange(N), shape), axis=-1)
    for which, qe in ((N, problem.start), (N + 1, problem.goal)):
        kr = np.clip(np.rint((qe - problem.q_min) / delta), 0, np.array(shape) - 1)
        near = np.flatnonzero(np.all(np.abs(coords - kr) <= 1, axis=1) & valid)
        near = near[np.asarray(problem.motion_valid(qe, q[near]), dtype=bool)] if near.size else near
        if near.size == 0:
            near = np.array([int(np.argmin(np.where(valid, np.linalg.norm(q - qe, axis=1), np.inf)))])
        c = 0.5 * (problem.static_cost_rate(qe) + rate[near]) * np.linalg.norm(q[near] - qe, axis=1)
        r = np.concatenate([r, np.full(near.size, which) if which == N else near])
        cc = np.concatenate([cc, near if which == N else np.full(near.size, which)])
        ww = np.concatenate([ww, c])
    A = csr_matrix((ww, (r.astype(np.int32), cc.astype(np.int32))), shape=(N + 2, N + 2))
    del r, cc, ww, coords
    t1 = time.perf_counter()
    dist = dijkstra(A, directed=True, indices=N)
    t2 = time.perf_counter()
    return {"cost": float(dist[N + 1]), "build_time_s": t1 - t0, "solve_time_s": t2 - t1,
            "edges": int(A.nnz), "nodes": N}


def networkx_reference(res_deg: float, scenario: str) -> dict[str, Any]:
    """networkx's Dijkstra on our lattice's edges (graph build = our lattice + adding the edges)."""
    import networkx as nx

    from benchmarks.scenarios import load_scenario
    from planners.grid.lattice import build_lattice

    p = load_scenario(scenario)
    t0 = time.perf_counter()
    lat = build_lattice(p, float(np.deg2rad(res_deg)), "full")
    ends = _connectors(p, lat)
    G = nx.Graph()
    G.add_weighted_edges_from(("S", int(v), float(c)) for v, c in zip(ends.starts, ends.start_costs, strict=True))
    G.add_weighted_edges_from((int(v), "G", float(c)) for v, c in zip(ends.goals, ends.goal_costs, strict=True))
    D = len(lat.steps)
    for d in range(D // 2, D):
        v = np.flatnonzero((lat.edge_bits[:, d >> 3] >> np.uint8(d & 7)) & np.uint8(1))
        u = v + lat.dir_offset[d]
        w = 0.5 * (lat.rate[v] + lat.rate[u]) * lat.dir_length[d]
        G.add_weighted_edges_from(zip(v.tolist(), u.tolist(), w.tolist(), strict=True))
    t1 = time.perf_counter()
    cost = nx.dijkstra_path_length(G, "S", "G")
    t2 = time.perf_counter()
    return {"cost": cost, "build_time_s": t1 - t0, "solve_time_s": t2 - t1}


_NX_CHILD = """
import json, sys
from benchmarks.perf.grid import networkx_reference
print(json.dumps(networkx_reference(float(sys.argv[1]), sys.argv[2])))
"""


def _networkx(res_deg: float, scenario: str, limit_s: float, in_process: bool = False,
              repeats: int = NETWORKX_REPEATS) -> dict[str, Any] | None:
    """networkx on our lattice, the fastest (build + solve) of ``repeats`` child processes, each killed after
    limit_s (None then), or once in this one. Best of several like ours: one run on a VM whose speed drifts
    by up to 2x measured networkx at 5.9 and 11.4 s in two perf runs, which moved the ratio by as much."""
    try:
        import networkx  # noqa: F401
    except ImportError:
        return None
    if in_process:
        return networkx_reference(res_deg, scenario)
    best: dict[str, Any] | None = None
    for _ in range(repeats):
        try:
            out = subprocess.run([sys.executable, "-c", _NX_CHILD, str(res_deg), scenario], capture_output=True,
                                 text=True, timeout=limit_s, check=True)
        except subprocess.TimeoutExpired:
            return None
        except subprocess.CalledProcessError as exc:
            raise LiftbenchError(f"networkx reference failed: {exc.stderr.strip()[-500:]}") from exc
        r = json.loads(out.stdout.strip().splitlines()[-1])
        if best is None or r["build_time_s"] + r["solve_time_s"] < best["build_time_s"] + best["solve_time_s"]:
            best = r
    return best


PLAN_1DEG_CASE = f"{GRID_SCENARIO}@1deg plan"
PLAN_1DEG_LIMIT_S = 900.0
PLAN_1DEG_REPEATS = 2  # child processes; the fastest solve is reported, the largest memory

_PLAN_CHILD = """
import contextlib, io, json, resource, sys, time
t0 = time.perf_counter()
from benchmarks.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    rc = main(["plan", sys.argv[1], "--planner", "dijkstra", "--set", "resolution_deg=" + sys.argv[2],
               "--time-limit", sys.argv[3], "--json"])
wall = time.perf_counter() - t0
plan = json.loads(buf.getvalue())
st = plan.get("stats", {})
try:  # VmHWM: this process's own high-water mark (ru_maxrss keeps the parent's RSS at fork)
    peak = int(open("/proc/self/status").read().split("VmHWM:")[1].split()[0]) / 1024
except (OSError, IndexError, ValueError):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"rc": rc, "wall_time_s": wall, "peak_rss_mb": peak,
                  "status": plan.get("status"), "cost": plan.get("cost"),
                  **{k: st.get(k) for k in ("solve_time_s", "build_time_s", "search_time_s", "lattice_nodes",
                                             "expanded", "generated", "search_bytes", "lattice_bytes")}}))
"""


def plan_in_child(res_deg: float = 1.0, scenario: str = GRID_SCENARIO, limit_s: float = PLAN_1DEG_LIMIT_S) -> dict:
    """``liftbench plan SCENARIO --planner dijkstra --set resolution_deg=RES`` in a child process: one grid row."""
    base = {"section": "grid", "case": f"{scenario}@{res_deg:g}deg plan", "resolution_deg": res_deg,
            "implementation": "liftbench plan (child process)"}
    try:
        out = subprocess.run([sys.executable, "-c", _PLAN_CHILD, scenario, f"{res_deg:g}", f"{limit_s:g}"],
                             capture_output=True, text=True, timeout=limit_s + 120, check=True)
    except subprocess.TimeoutExpired:
        return {**base, "status": f"not finished in {limit_s + 120:g} s"}
    except subprocess.CalledProcessError as exc:
        raise LiftbenchError(f"liftbench plan at {res_deg:g} deg failed: {exc.stderr.strip()[-500:]}") from exc
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {**base, "status": r["status"], "cost": r["cost"], "total_time_s": r["solve_time_s"],
            "build_time_s": r["build_time_s"], "solve_time_s": r["search_time_s"], "wall_time_s": r["wall_time_s"],
            "peak_rss_mb": r["peak_rss_mb"], "lattice_nodes": r["lattice_nodes"], "expanded": r["expanded"],
            "relaxations": r["generated"], "relaxations_per_s": _per_s(r["generated"], r["search_time_s"]),
            "search_bytes": r["search_bytes"], "lattice_bytes": r["lattice_bytes"]}


def best_plan_in_child(res_deg: float = 1.0, repeats: int = PLAN_1DEG_REPEATS) -> dict:
    """:func:`plan_in_child` ``repeats`` times: the row of the fastest solve (the best-of convention of every
    timed figure here), with the largest peak resident memory of all of them (memory is not a best-of
    figure) and the solve times of every run in ``solve_times_s``."""
    runs = [plan_in_child(res_deg) for _ in range(max(int(repeats), 1))]
    done = [r for r in runs if r.get("total_time_s") is not None]
    if not done:
        return runs[-1]
    best = dict(min(done, key=lambda r: r["total_time_s"]))
    best["peak_rss_mb"] = max(r["peak_rss_mb"] for r in done)
    best["solve_times_s"] = json.dumps([round(r["total_time_s"], 4) for r in done])
    return best


def perf_grid(quick: bool = False) -> list[dict]:
    """Rows of the grid section (see the module docstring)."""
    from benchmarks.scenarios import load_scenario
    from planners.grid.lattice import warmup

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
        # ours and both scipy variants interleaved, best of GRID_REPEATS each (the machine may be shared)
        timed = _interleaved_best([lambda res=res: _ours(problem, res), lambda res=res: _scipy_shared(problem, res),
                                   lambda res=res: _scipy_dense(problem, res)], 1 if quick else GRID_REPEATS)
        (plan, t_ours), (sh, t_sh), (de, t_de) = timed
        _, m_ours = _peak_mb(lambda res=res: _ours(problem, res))
        st = plan.stats
        ours = {**base, "implementation": "liftbench-dijkstra", "status": plan.status.value,
                "cost": plan.cost, "total_time_s": t_ours, "build_time_s": st.get("build_time_s"),
                "solve_time_s": st.get("search_time_s"), "peak_mb": m_ours,
                "lattice_nodes": st.get("lattice_nodes"), "edges": None, "expanded": st.get("expanded"),
                "relaxations": st.get("generated"), "relaxations_per_s": _per_s(st.get("generated"),
                                                                                st.get("search_time_s")),
                "warmup_s": warm_s}
        _, m_sh = _peak_mb(lambda res=res: _scipy_shared(problem, res))
        ours["edges"] = sh["edges"]
        shared = {**base, "implementation": "scipy-shared", "cost": sh["cost"], "total_time_s": t_sh,
                  "build_time_s": sh["build_time_s"], "solve_time_s": sh["solve_time_s"], "peak_mb": m_sh,
                  "lattice_nodes": sh["nodes"], "edges": sh["edges"],
                  "relaxations_per_s": _per_s(sh["edges"], sh["solve_time_s"])}
        _, m_de = _peak_mb(lambda res=res: _scipy_dense(problem, res))
        dense = {**base, "implementation": "scipy-dense", "cost": de["cost"], "total_time_s": t_de,
                 "build_time_s": de["build_time_s"], "solve_time_s": de["solve_time_s"], "peak_mb": m_de,
                 "lattice_nodes": de["nodes"], "edges": de["edges"],
                 "relaxations_per_s": _per_s(de["edges"], de["solve_time_s"])}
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
                         "relaxations": p2.stats.get("generated"),
                         "relaxations_per_s": _per_s(p2.stats.get("generated"), p2.stats.get("search_time_s")),
                         "expansion_ratio_vs_dijkstra": st["expanded"] / max(p2.stats.get("expanded", 1), 1),
                         "gap_to_dijkstra": p2.cost / plan.cost - 1.0,
                         "corridor_width": p2.stats.get("corridor_width"),
                         "stages": p2.stats.get("stages")})
    rows += extended_stencil(problem, EXTENDED_RESOLUTION_DEG if not quick else GRID_QUICK_RESOLUTIONS_DEG[0],
                             rows, 1 if quick else GRID_REPEATS)
    if not quick:
        rows.append(best_plan_in_child(1.0))
    # the figures against the continuous optimum are their own section (``liftbench perf optimality``)
    return rows + scaling_fits(rows) + lattice_check_rows(quick)


def lattice_check_rows(quick: bool = False) -> list[dict]:
    """The lattice build on shelf with the certified motion check against the old sampled one."""
    from benchmarks.scenarios import load_scenario
    from planners.grid.lattice import build_lattice
    from planners.problem.motion import sampled_motion_valid_reference

    problem = load_scenario(LATTICE_CHECK_SCENARIO)
    res = LATTICE_CHECK_QUICK_RES_DEG if quick else LATTICE_CHECK_RES_DEG
    delta = float(np.deg2rad(res))

    def sampled(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        return sampled_motion_valid_reference(problem, qa, qb)

    checks = {"certified": None, "sampled-reference": sampled}
    build_lattice(problem, float(np.deg2rad(30.0)))  # first-call paths
    best: dict[str, float] = {}
    stats: dict[str, dict] = {}
    edges: dict[str, int] = {}
    for _ in range(LATTICE_CHECK_REPEATS):
        for name, fn in checks.items():
            lat, t = _timed(lambda fn=fn: build_lattice(problem, delta, motion_check=fn))
            best[name] = min(best.get(name, math.inf), t)
            stats[name] = dict(lat.stats)
            edges[name] = lat.edge_count()
            del lat
    case = f"{LATTICE_CHECK_SCENARIO}@{res:g}deg:lattice-check"
    rows = []
    for name in checks:
        st = stats[name]
        rows.append({"section": "grid", "case": case, "implementation": f"lattice-{name}", "resolution_deg": res,
                     "total_time_s": best[name], "build_time_s": best[name], "edges": edges[name],
                     "edges_certified": st.get("edges_certified"), "edges_dense_checked": st.get("edges_dense_checked"),
                     "edges_dense_valid": st.get("edges_dense_valid"),
                     "ratio_certified_to_sampled": best["certified"] / best["sampled-reference"]})
    return rows


EXTENDED_RESOLUTION_DEG = 3.0


def extended_stencil(problem, res: float, rows: list[dict], repeats: int) -> list[dict]:
    """``dijkstra`` with ``connectivity="extended"`` against the full stencil at one resolution (when available)."""
    from planners.grid.lattice import CONNECTIVITIES

    base = {"section": "grid", "case": f"{GRID_SCENARIO}@{res:g}deg", "resolution_deg": res,
            "implementation": "liftbench-dijkstra-extended"}
    if "extended" not in CONNECTIVITIES:
        return [{**base, "status": "connectivity='extended' not available"}]
    (full, t_full), (ext, t_ext) = _interleaved_best(
        [lambda: _ours(problem, res), lambda: _ours(problem, res, connectivity="extended")], repeats)
    return [{**base, "status": ext.status.value, "cost": ext.cost, "total_time_s": t_ext,
             "build_time_s": ext.stats.get("build_time_s"), "solve_time_s": ext.stats.get("search_time_s"),
             "expanded": ext.stats.get("expanded"), "relaxations": ext.stats.get("generated"),
             "time_ratio_vs_full": t_ext / t_full, "full_time_s": t_full,
             "gap_to_dijkstra": ext.cost / full.cost - 1.0}]


def _per_s(count: Any, seconds: Any) -> float | None:
    if count is None or not seconds:
        return None
    return float(count) / float(seconds)


GRID_IMPLEMENTATIONS = ("liftbench-dijkstra", "scipy-shared", "scipy-dense", "networkx", "liftbench-astar",
                        "liftbench-modified_dijkstra")


def _grid_series(rows: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray, list[float]]]:
    """implementation -> (lattice nodes, total time s, resolutions deg) over the measured resolutions."""
    nodes_of = {r["case"]: r.get("lattice_nodes") for r in rows
                if r.get("section") == "grid" and r.get("implementation") == "liftbench-dijkstra"}
    out = {}
    for impl in GRID_IMPLEMENTATIONS:
        pts = [(nodes_of.get(r["case"]), r.get("total_time_s"), r.get("resolution_deg")) for r in rows
               if r.get("section") == "grid" and r.get("implementation") == impl]
        pts = [p for p in pts if p[0] and p[1] is not None and math.isfinite(p[1]) and p[1] > 0]
        if pts:
            out[impl] = (np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float),
                         [p[2] for p in pts])
    return out


def scaling_fits(rows: list[dict]) -> list[dict]:
    """Fitted exponent k of total time ~ c * nodes^k per implementation (log-log least squares).

    One row per implementation measured at two or more resolutions: case ``fit``, ``exponent``
    (k), ``coefficient_s`` (c), the resolutions used, and the largest |residual| in log10.
    """
    out = []
    for impl, (n, t, res) in _grid_series(rows).items():
        if len(n) < 2:
            continue
        k, logc = np.polyfit(np.log(n), np.log(t), 1)
        resid = np.log10(t) - (k * np.log10(n) + logc / np.log(10))
        out.append({"section": "grid", "case": "fit", "implementation": impl, "exponent": float(k),
                    "coefficient_s": float(np.exp(logc)), "points": len(n), "resolutions_deg": res,
                    "max_abs_log10_residual": float(np.max(np.abs(resid)))})
    return out


PLOTTED = ("liftbench-dijkstra", "scipy-shared", "scipy-dense", "networkx")


def plot_scaling(rows: list[dict], path: Path) -> Path | None:
    """Log-log plot of end-to-end time against lattice nodes (ours, both scipy variants, networkx) with fitted lines.

    Returns the path written, or None when no grid row has a time.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {k: v for k, v in _grid_series(rows).items() if k in PLOTTED}
    if not series:
        return None
    fits = {r["implementation"]: r for r in rows if r.get("section") == "grid" and r.get("case") == "fit"}
    styles = {"liftbench-dijkstra": ("C0", "o", "liftbench dijkstra"),
              "scipy-shared": ("C1", "s", "scipy csgraph (our lattice's edges)"),
              "scipy-dense": ("C2", "^", "scipy csgraph (graph built with numpy)"),
              "networkx": ("C3", "D", "networkx")}
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for impl, (n, t, _res) in series.items():
        color, marker, label = styles[impl]
        if impl in fits:
            f = fits[impl]
            label += f"  (k = {f['exponent']:.2f})"
            xx = np.geomspace(n.min(), n.max(), 20)
            ax.plot(xx, f["coefficient_s"] * xx ** f["exponent"], color=color, lw=0.8, alpha=0.6)
        ax.plot(n, t, marker=marker, color=color, ls="none", label=label)
    if "liftbench-dijkstra" in series:
        n, t, res = series["liftbench-dijkstra"]
        for nn, tt, rd in zip(n, t, res, strict=True):
            ax.annotate(f"{rd:g}°", (nn, tt), textcoords="offset points", xytext=(0, -11), ha="center",
                        fontsize=7, color="C0")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("lattice nodes (thesis-lift, 26-neighbour)")
    ax.set_ylabel("end-to-end time, s (build + search)")
    ax.set_title("Grid search: time against lattice size (k = fitted exponent)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    from benchmarks.report.figures import save

    return save(fig, path)


def _format_grid(rows: list[dict]) -> str:
    fits = [r for r in rows if r.get("case") == "fit"]
    checks = [r for r in rows if str(r.get("case", "")).endswith(":lattice-check")]
    plans = [r for r in rows if r.get("case") == PLAN_1DEG_CASE]
    rows = [r for r in rows if r.get("case") not in ("fit", PLAN_1DEG_CASE) and r not in checks]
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
    opt = [r for r in rows if "gap_to_continuous_optimum" in r or r["implementation"] == "continuous-optimum"]
    if opt:
        lines.append("  against the continuous optimum (exact static cost of each path; time / dijkstra full):")
        for r in opt:
            if r["implementation"] == "continuous-optimum":
                lines.append(f"    {r['case']}: estimate {_fmt(r.get('cost'))} +- {_fmt(r.get('error_bar_rel'))} "
                             f"(relative, {r.get('method')})")
            else:
                lines.append(f"    {r['case']}: {r['implementation']} gap {_fmt(r.get('gap_to_continuous_optimum'))}"
                             f", time ratio {_fmt(r.get('time_ratio_vs_dijkstra_full'))}")
    for r in plans:
        lines.append(f"  {r['case']}: solve {_fmt(r.get('total_time_s'))} s (build {_fmt(r.get('build_time_s'))} s "
                     f"+ search {_fmt(r.get('solve_time_s'))} s), process {_fmt(r.get('wall_time_s'))} s, "
                     f"peak RSS {_fmt(r.get('peak_rss_mb'))} MB, {_fmt(r.get('lattice_nodes'))} nodes, "
                     f"{_fmt(r.get('relaxations_per_s'))} relaxations/s, {r.get('status')}")
    if fits:
        lines.append("  fitted exponent k of total time ~ nodes^k (log-log least squares over "
                     + ", ".join(f"{x:g}" for x in fits[0]["resolutions_deg"]) + " deg):")
        lines.append("    " + ", ".join(f"{f['implementation']} {f['exponent']:.3f}"
                                        + (f" ({f['points']} pts)" if f["points"] != fits[0]["points"] else "")
                                        for f in fits))
    if checks:
        lines.append(f"  lattice build, {checks[0]['case'].split(':')[0]}: "
                     + ", ".join(f"{r['implementation']} {_fmt(r['build_time_s'])} s "
                                 f"({_fmt(r.get('edges_dense_checked'))} edges past the bound)" for r in checks)
                     + f"; certified / sampled {_fmt(checks[0]['ratio_certified_to_sampled'])} (target <= 1.2)")
    return "\n".join(lines)

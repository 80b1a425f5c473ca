"""``liftbench perf grid`` figures of path optimality: modified_dijkstra's certificate on random cluttered problems.

:func:`random_cluttered_problem` is a small generator (a shipped scenario's arm, random discs in
its reach, random valid start and goal) used by this measurement and by the tests;
:func:`certificate_study` runs ``dijkstra`` and ``modified_dijkstra`` (with and without
``certify``) on many of them and counts how often the certificate holds, how often the
uncertified corridor is suboptimal, and what certifying costs.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from planners.base import Budget, get_planner
from planners.problem import Problem
from planners.problem.obstacles import Circle

OPTIMALITY_REPEATS = 3  # interleaved runs per planner and scenario at least; the best time is reported
OPTIMALITY_MIN_TIME_S = 0.25  # ... and more runs until each planner has run this long (two-link: ms per plan)


def random_cluttered_problem(seed: int, scenario: str = "thesis-lift", discs: tuple[int, int] = (3, 7)) -> Problem:
    """A shipped scenario's arm among a random number of discs (radius 0.04-0.12 m), random valid ends.

    Discs are centred within 0.9 x the arm's reach; start and goal are drawn uniformly in the
    joint bounds until both are valid (and at least 30 deg apart in some joint).
    """
    from benchmarks.scenarios import load_scenario

    base = load_scenario(scenario)
    rng = np.random.default_rng(seed)
    reach = float(np.sum(base.arm.lengths))
    k = int(rng.integers(discs[0], discs[1] + 1))
    obs = []
    for _ in range(k):
        r = float(rng.uniform(0.2, 0.9) * reach)
        a = float(rng.uniform(-np.pi, np.pi))
        obs.append(Circle(center_m=(r * math.cos(a), r * math.sin(a)), radius_m=float(rng.uniform(0.04, 0.12))))
    p = base.replace(obstacles=tuple(obs), link_radius_m=0.02, name=f"cluttered-{scenario}-{seed}")
    for _ in range(10_000):
        q = rng.uniform(p.q_min, p.q_max, size=(2, p.n))
        if bool(np.all(p.is_valid(q))) and np.max(np.abs(q[0] - q[1])) > np.deg2rad(30):
            return p.replace(start=q[0], goal=q[1])
    raise RuntimeError(f"no valid start/goal pair found for seed {seed}")


def certificate_study(n: int = 100, resolution_deg: float = 4.0, scenario: str = "thesis-lift",
                      seed0: int = 0) -> dict[str, Any]:
    """dijkstra vs modified_dijkstra (certify off / on) on ``n`` random cluttered problems.

    Returns counts (solved, certified, suboptimal, suboptimal and certified: must be 0,
    certify=true differing from dijkstra: must be 0), the worst gap, and median times.
    """
    rows = []
    for i in range(n):
        p = random_cluttered_problem(seed0 + i, scenario)
        d = get_planner("dijkstra", resolution_deg=resolution_deg).plan(p, Budget(120))
        if not d.solved:
            continue
        t0 = time.perf_counter()
        m = get_planner("modified_dijkstra", resolution_deg=resolution_deg).plan(p, Budget(120))
        tm = time.perf_counter() - t0
        t0 = time.perf_counter()
        mc = get_planner("modified_dijkstra", resolution_deg=resolution_deg, certify=True).plan(p, Budget(120))
        tc = time.perf_counter() - t0
        if not m.solved:
            continue
        rows.append({"gap": m.cost / d.cost - 1, "certified": m.stats["optimality"] == "certified",
                     "certify_gap": mc.cost / d.cost - 1 if mc.solved else math.nan,
                     "t_d": d.stats["solve_time_s"], "t_m": tm, "t_c": tc,
                     "t_cert": m.stats.get("certificate_time_s", 0.0),
                     "exp_d": d.stats["expanded"], "exp_m": m.stats["expanded"], "exp_c": mc.stats.get("expanded")})
    sub = [r for r in rows if r["gap"] > 1e-9]

    def med(key: str) -> float:
        return float(np.median([r[key] for r in rows])) if rows else math.nan

    return {"problems": n, "solved": len(rows), "certified": sum(r["certified"] for r in rows),
            "suboptimal": len(sub), "suboptimal_and_certified": sum(r["certified"] for r in sub),
            "worst_gap": max((r["gap"] for r in rows), default=math.nan),
            "certify_true_differs": sum(abs(r["certify_gap"]) > 1e-9 for r in rows),
            "median_time_dijkstra_s": med("t_d"), "median_time_modified_s": med("t_m"),
            "median_time_modified_certify_s": med("t_c"), "median_certificate_time_s": med("t_cert"),
            "median_expanded_dijkstra": med("exp_d"), "median_expanded_modified": med("exp_m"),
            "median_expanded_modified_certify": med("exp_c")}


def perf_optimality(quick: bool = False, resolution_deg: float = 2.0) -> list[dict]:
    """Rows of the grid section against the continuous optimum, on every shipped scenario (skipped with --quick).

    Per scenario: the estimate (:func:`benchmarks.optimum.estimate_optimum`) with its relative
    error bar, and ``dijkstra`` full, ``dijkstra`` extended and ``fast_marching`` at
    ``resolution_deg``: time (the three run interleaved, best of ``OPTIMALITY_REPEATS`` rounds or more,
    until each has run ``OPTIMALITY_MIN_TIME_S``, after every
    kernel the planners use is compiled), exact static cost of the path, gap to the estimate, and
    time relative to ``dijkstra`` full measured in the same run.
    """
    if quick:
        return []
    from benchmarks.optimum import estimate_optimum
    from benchmarks.perf.grid import _interleaved_best
    from benchmarks.scenarios import list_scenarios, load_scenario
    from planners.grid.fast_marching import warmup as fm_warmup
    from planners.grid.grid_planners import warmup

    warmup()
    fm_warmup()
    rows: list[dict] = []
    for name in list_scenarios():
        p = load_scenario(name)
        case = f"{name}@{resolution_deg:g}deg"
        est = estimate_optimum(p)
        rows.append({"section": "grid", "case": case, "implementation": "continuous-optimum",
                     "cost": est.estimate, "error_bar_rel": est.error_bar_rel, "method": est.method,
                     "total_time_s": est.seconds, "best_path_cost": est.best_path_cost})
        ref_t = None
        entries = (("dijkstra-full", "dijkstra", {"connectivity": "full"}),
                   ("dijkstra-extended", "dijkstra", {"connectivity": "extended"}),
                   ("fast_marching", "fast_marching", {}))
        timed = _interleaved_best([lambda planner=planner, opts=opts, p=p: get_planner(
            planner, resolution_deg=resolution_deg, **opts).plan(p, Budget(600)) for _, planner, opts in entries],
            OPTIMALITY_REPEATS, OPTIMALITY_MIN_TIME_S)
        for (impl, _, _), (plan, t) in zip(entries, timed, strict=True):
            cost = float(p.path_static_cost_exact(plan.waypoints)) if plan.solved else math.nan
            ref_t = t if impl == "dijkstra-full" else ref_t
            rows.append({"section": "grid", "case": case, "implementation": impl, "status": plan.status.value,
                         "cost": cost, "total_time_s": t, "gap_to_continuous_optimum": cost / est.estimate - 1,
                         "time_ratio_vs_dijkstra_full": t / ref_t if ref_t else None})
    return rows

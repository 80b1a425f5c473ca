"""The reference optimum of a problem: the continuous optimum of the static objective, estimated with an error bar.

Two converging families of numbers, both from ``fast_marching`` (scikit-fmm), which, unlike a
lattice search (whose limit is the lattice metric's optimum, several percent higher), converges
to the continuous optimum:

1. fast marching's value function at the start, u_h, at three spacings in a constant ratio r
   (default 4.5, 3, 2 deg: r = 1.5);
2. the exact static cost J_N of fast marching's path polished by ``collocation`` in static
   mode, with N = 25, 50, 100 intervals (r = 2): for each N the better of two starts, fast
   marching's path at the middle spacing (or another whose path is valid) and the previous N's
   answer (a refinement sequence: a polyline of N pieces contains the one of N / 2, so the
   sequence stays in one basin; started from fast marching alone, thesis-lift's N = 100 solve
   once landed 0.2 % above its N = 50 one and broke the family's monotone convergence). Each J_N
   is the cost of a verified path, so an upper bound of the optimum, and its discretisation
   error is smooth in 1 / N (a polyline of N pieces near a smooth optimal curve).

For each family: the observed order p = ln((x1 - x2) / (x2 - x3)) / ln r (monotone convergence
required), Richardson's extrapolation x* = x3 - (x2 - x3) / (r^p - 1), and as the error bar
Roache's grid convergence index GCI = 1.25 |x3 - x2| / (r^p - 1) (safety factor 1.25 for three
grids with an observed order). Without monotone convergence there is no observed order: the
finest value, with 3 x the largest difference as its bar (said in ``note``).

The headline estimate is the collocation family's (measured: order ~1.4-1.9, bars 0.02-0.34 %,
within 0.05 % of an independent L-BFGS optimiser on two-link and thesis-lift), or fast marching's
when the polish is off or does not converge monotonically. Fast marching's values converge
erratically (thesis-lift, order 2: 5537, 5435, 5375, 5377 at 6, 3, 2, 1.5 deg, with or without
the torque masks, so the point source, not the masks, limits them) and stay as a cross-check.
Whatever the extrapolation does, every verified path is an upper bound: an estimate above the
best one is replaced by it (shelf: both families fail to converge monotonically), and when it
lies below the band the bar is widened to reach it.

:func:`estimate_optimum` does one problem; :func:`run_optima` all problems of a run
(``optima.csv``, columns :data:`benchmarks.tables.OPTIMA_COLUMNS`), once each.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from planners.base import Budget, PlannerError, get_planner
from planners.problem import Problem

DEFAULT_RESOLUTIONS_DEG = (4.5, 3.0, 2.0)
# in a run (optima.csv), coarser: fast marching is the cross-check and the warm start there, and the
# headline comes from the collocation family; keeps the default suite's extra time small
RUN_RESOLUTIONS_DEG = (6.0, 4.0, 8.0 / 3.0)
POLISH_INTERVALS = (25, 50, 100)
GCI_SAFETY = 1.25


@dataclass
class OptimumEstimate:
    """The continuous optimum of one problem's static objective, (N·m)^2·rad.

    Attributes:
        problem: the problem's name.
        resolutions_deg: fast marching spacings, coarsest first.
        fmm_values: value function at the start on each grid.
        fmm_path_costs: exact static cost of fast marching's path on each grid (nan if it failed).
        fmm_estimate, fmm_error_bar, fmm_order: Richardson on fmm_values (see the module docstring).
        polish_intervals: collocation N of the polish family; polish_costs: their exact path costs.
        polish_order: observed order of the polish family (nan: not monotone or not run).
        method: which family gave ``estimate``: "collocation" or "fast_marching".
        observed_order: p of that family.
        estimate: the continuous optimum's estimate; error_bar: the half-width of its band.
        best_path_cost: the best verified path's exact static cost (an upper bound of the optimum).
        best_path_source: which path that is.
        seconds: wall time of the estimate.
        note: anything the reader must know (fallbacks, widened bar).
        waypoints: the best verified path, (k, n) rad (not written to tables).
    """

    problem: str
    resolutions_deg: list[float]
    fmm_values: list[float]
    fmm_path_costs: list[float]
    fmm_estimate: float
    fmm_error_bar: float
    fmm_order: float
    polish_intervals: list[int]
    polish_costs: list[float]
    polish_order: float
    method: str
    observed_order: float
    estimate: float
    error_bar: float
    best_path_cost: float
    best_path_source: str
    seconds: float
    note: str = ""
    waypoints: np.ndarray | None = field(default=None, repr=False)

    @property
    def error_bar_rel(self) -> float:
        return self.error_bar / self.estimate if self.estimate > 0 else math.nan

    @property
    def polished_cost(self) -> float:
        """The finest polish's cost (nan if none)."""
        return self.polish_costs[-1] if self.polish_costs else math.nan

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("waypoints")
        d["error_bar_rel"] = self.error_bar_rel
        return json.loads(json.dumps(d, default=float).replace("NaN", "null").replace("Infinity", "null"))


def richardson(values: list[float], ratio: float) -> tuple[float, float, float, str]:
    """(estimate, error bar, observed order, note) from three values on spacings h, h/r, h/r^2."""
    u1, u2, u3 = (float(v) for v in values)
    d12, d23 = u1 - u2, u2 - u3
    if all(map(math.isfinite, (u1, u2, u3))) and d23 != 0 and d12 / d23 > 1.0:
        p = math.log(d12 / d23) / math.log(ratio)
        f = ratio ** p - 1.0
        return u3 - d23 / f, GCI_SAFETY * abs(d23) / f, p, ""
    spread = max(abs(d12), abs(d23)) if all(map(math.isfinite, (u1, u2, u3))) else math.inf
    return u3, 3.0 * spread, math.nan, "no monotone convergence: the finest value, bar 3 x the largest difference"


def _exact_cost(problem: Problem, plan: Any) -> float:
    if plan.solved and plan.waypoints is not None and problem.path_valid(plan.waypoints):
        return float(problem.path_static_cost_exact(plan.waypoints))
    return math.nan


def estimate_optimum(problem: Problem, resolutions_deg: tuple[float, ...] = DEFAULT_RESOLUTIONS_DEG,
                     polish: bool = True, order: int = 2, time_limit_s: float = 300.0,
                     known_paths: list[tuple[str, float]] | None = None,
                     polish_intervals: tuple[int, ...] = POLISH_INTERVALS) -> OptimumEstimate:
    """The continuous optimum of ``problem`` with an error bar (see the module docstring).

    Args:
        resolutions_deg: three fast marching spacings in a constant ratio, coarsest first (degrees).
        polish: run the collocation family (else the estimate is fast marching's).
        order: scikit-fmm's stencil order.
        known_paths: (source, exact cost) of other verified paths (e.g. a run's best).
        polish_intervals: three collocation N in a constant ratio, coarsest first.
    """
    res = [float(r) for r in resolutions_deg]
    if len(res) != 3 or not (res[0] > res[1] > res[2] > 0):
        raise ValueError(f"resolutions_deg must be three decreasing spacings, got {resolutions_deg}")
    r1, r2 = res[0] / res[1], res[1] / res[2]
    if abs(r1 - r2) > 1e-6 * r1:
        raise ValueError(f"resolutions_deg must have a constant ratio, got {res} (ratios {r1:.4g}, {r2:.4g})")
    t0 = time.perf_counter()
    values, costs = [], []
    best: tuple[float, str, Any] = (math.inf, "", None)
    notes = []
    for r in res:
        # one-sided marches at every spacing: u(start) of one scheme, whose error Richardson extrapolates
        plan = get_planner("fast_marching", resolution_deg=r, order=order, search_direction="forward").plan(
            problem, Budget(time_limit_s))
        values.append(float(plan.stats.get("u_start", math.nan)))
        c = _exact_cost(problem, plan)
        costs.append(c)
        if c < best[0]:
            best = (c, f"fast_marching@{r:g}deg", plan.waypoints)
        if plan.stats.get("order_fallback"):
            notes.append(f"{r:g} deg: {plan.stats['order_fallback']}")
    f_est, f_bar, f_p, f_note = richardson(values, r1)
    p_costs: list[float] = []
    p_est = p_bar = p_p = math.nan
    p_note = "not run"
    warm = next((res[i] for i in (1, 2, 0) if math.isfinite(costs[i])), None)  # a grid whose path is valid
    if polish and warm is None:
        p_note = "no fast marching path to warm-start from"
    if polish and warm is not None:
        try:
            prev = None  # the previous N's best path: the refinement sequence's start
            for N in polish_intervals:
                starts = [(f"warm from fast_marching@{warm:g}deg",
                           {"warm_start": "fast_marching", "warm_start_fraction": 0.5,
                            "warm_start_options": {"resolution_deg": warm, "order": order,
                                                   "search_direction": "forward"}})]
                if prev is not None:
                    starts.append((f"from the N={prev[0]} path", {"initial_path": prev[1]}))
                got: tuple[float, str, Any] = (math.inf, "", None)
                for label, kw in starts:
                    plan = get_planner("collocation", mode="static", N=int(N), **kw).plan(problem, Budget(time_limit_s))
                    c = _exact_cost(problem, plan)
                    if c < got[0]:
                        got = (c, label, plan.waypoints)
                c = got[0]
                p_costs.append(c)
                if c < best[0]:
                    best = (c, f"collocation static N={N}, {got[1]}", got[2])
                if math.isfinite(c):
                    prev = (N, np.asarray(got[2], dtype=float))
                else:  # (the last start's plan says why)
                    notes.append(f"collocation N={N}: {plan.status.value} {plan.message[:100]}")
            p_est, p_bar, p_p, p_note = richardson(p_costs, polish_intervals[1] / polish_intervals[0])
        except PlannerError as exc:  # collocation not installed
            notes.append(f"collocation polish skipped: {exc}")
    if p_costs and not p_note and math.isfinite(p_est):
        method, est, bar, p = "collocation", p_est, p_bar, p_p
    else:
        method, est, bar, p = "fast_marching", f_est, f_bar, f_p
        if f_note:
            notes.append(f"fast marching: {f_note}")
        if polish and p_note:
            notes.append(f"collocation family: {p_note}")
    for src, c in known_paths or []:
        if math.isfinite(c) and c < best[0]:
            best = (float(c), src, None)
    if math.isfinite(best[0]) and best[0] < est:
        # above an upper bound: the extrapolation is wrong; the verified path is the better estimate
        notes.append(f"estimate {est:.6g} above the verified path {best[0]:.6g}: the path's cost is used")
        est = best[0]
    if math.isfinite(best[0]) and best[0] < est - bar:
        notes.append(f"bar widened to the verified path {best[0]:.6g} below the band")
        bar = est - best[0]
    return OptimumEstimate(problem=problem.name, resolutions_deg=res, fmm_values=values, fmm_path_costs=costs,
                           fmm_estimate=f_est, fmm_error_bar=f_bar, fmm_order=f_p,
                           polish_intervals=[int(n) for n in polish_intervals] if p_costs else [],
                           polish_costs=p_costs, polish_order=p_p, method=method, observed_order=p,
                           estimate=est, error_bar=bar, best_path_cost=best[0], best_path_source=best[1],
                           seconds=time.perf_counter() - t0, note="; ".join(notes), waypoints=best[2])


def optimum_row(scenario: str, sweep: str, key: str, e: OptimumEstimate) -> dict[str, Any]:
    """An ``optima.csv`` row (:data:`benchmarks.tables.OPTIMA_COLUMNS`)."""
    return {"scenario": scenario, "sweep": sweep, "problem": key,
            "resolutions_deg": json.dumps(e.resolutions_deg), "fmm_values": json.dumps(e.fmm_values),
            "fmm_path_costs": json.dumps([c if math.isfinite(c) else None for c in e.fmm_path_costs]),
            "fmm_estimate": e.fmm_estimate, "fmm_error_bar": e.fmm_error_bar,
            "polish_intervals": json.dumps(e.polish_intervals),
            "polish_costs": json.dumps([c if math.isfinite(c) else None for c in e.polish_costs]),
            "method": e.method, "observed_order": e.observed_order, "continuous_optimum_static_cost": e.estimate,
            "error_bar": e.error_bar, "error_bar_rel": e.error_bar_rel, "best_path_static_cost": e.best_path_cost,
            "best_path_source": e.best_path_source,
            "seconds": e.seconds, "note": e.note}


def resolution_series(problem: Problem, resolutions_deg: list[float],
                      planners: tuple[tuple[str, dict[str, Any]], ...] | None = None,
                      time_limit_s: float = 300.0) -> dict[str, list[float]]:
    """Static cost (exact closed form of the returned path) against resolution, label -> costs (nan on failure).

    Default planners: dijkstra full, dijkstra extended, fast_marching one-sided at every spacing (one
    scheme's convergence; the figure of :mod:`benchmarks.report.optimum_plot`).
    """
    planners = planners or (("dijkstra full", {"planner": "dijkstra", "connectivity": "full"}),
                            ("dijkstra extended", {"planner": "dijkstra", "connectivity": "extended"}),
                            ("fast_marching", {"planner": "fast_marching", "search_direction": "forward"}))
    out: dict[str, list[float]] = {}
    for label, spec in planners:
        opts = dict(spec)
        name = opts.pop("planner")
        row = []
        for r in resolutions_deg:
            plan = get_planner(name, resolution_deg=r, **opts).plan(problem, Budget(time_limit_s))
            ok = plan.solved and plan.waypoints is not None
            row.append(float(problem.path_static_cost_exact(plan.waypoints)) if ok else math.nan)
        out[label] = row
    return out


def run_optima(run_dir: Any, runs: list[Any], df: Any,
               resolutions_deg: tuple[float, ...] = RUN_RESOLUTIONS_DEG) -> Any:
    """``optima.csv`` of a finished run: one estimate per problem (scenario x scenario sweep point).

    Problems already in an existing ``optima.csv`` with the same resolutions are not recomputed
    (a resumed or re-finalised run). The run's best successful path per problem (its
    ``static_cost``) joins the verified paths. Returns the table (a DataFrame).
    """
    from pathlib import Path

    import pandas as pd

    from benchmarks.report.summary import problem_keys, success_mask
    from benchmarks.scenarios import apply_overrides, problem_from_dict
    from benchmarks.tables import OPTIMA_COLUMNS, canonical_json, read_table, write_table

    path = Path(run_dir) / "optima.csv"
    old: dict[str, dict[str, Any]] = {}
    if path.exists():
        prev = read_table(path, OPTIMA_COLUMNS)
        for _, r in prev.iterrows():
            if json.loads(r["resolutions_deg"]) == [float(x) for x in resolutions_deg]:
                old[str(r["problem"])] = r.to_dict()
    by_id = {r.run_id: r for r in runs}
    keys = problem_keys(df) if len(df) else pd.Series([], dtype="str")
    ok = success_mask(df) & df["static_cost"].notna() if len(df) else pd.Series([], dtype="bool")
    rows = []
    for key in dict.fromkeys(keys):
        if key in old:
            rows.append(old[key])
            continue
        sel = df[keys == key]
        spec = by_id.get(sel["run_id"].iloc[0])
        if spec is None:
            continue
        table = apply_overrides(spec.scenario_raw, spec.scenario_overrides, spec.scenario_source)
        problem = problem_from_dict(table, spec.scenario_source, default_name=spec.scenario)
        good = sel[ok[sel.index]]
        known = []
        if len(good):
            i = good["static_cost"].astype("float64").idxmin()
            known.append((f"{good.at[i, 'label']} (run {good.at[i, 'run_id']})", float(good.at[i, "static_cost"])))
        est = estimate_optimum(problem, resolutions_deg, known_paths=known)
        sweep = canonical_json({k: v for k, v in spec.scenario_overrides.items()})
        rows.append(optimum_row(spec.scenario, sweep, key, est))
    write_table(path, OPTIMA_COLUMNS, rows)
    return read_table(path, OPTIMA_COLUMNS)


def _floats(text: str, what: str) -> list[float]:
    from benchmarks.errors import LiftbenchError

    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise LiftbenchError(f"{what}: expected comma-separated degrees, got {text!r}") from None
    if not out or any(not (x > 0) for x in out):
        raise LiftbenchError(f"{what}: resolutions must be positive degrees, got {text!r}")
    return out


def cmd_optimum(args: Any) -> int:
    """``liftbench optimum SCENARIO [--json] [--plot FILE]``."""
    from benchmarks.errors import LiftbenchError
    from benchmarks.scenarios import load_scenario

    problem = load_scenario(args.scenario)
    res = _floats(args.resolutions, "--resolutions")
    try:
        est = estimate_optimum(problem, tuple(res), polish=not args.no_polish)
    except ValueError as exc:
        raise LiftbenchError(f"--resolutions: {exc}") from None
    out = est.to_dict()
    if args.plot:
        from benchmarks.report.optimum_plot import plot_cost_vs_resolution

        pres = sorted(_floats(args.plot_resolutions, "--plot-resolutions"), reverse=True)
        series = resolution_series(problem, pres)
        plot_cost_vs_resolution(args.plot, pres, series, est, title=problem.name)
        out["figure"] = {"file": str(args.plot), "resolutions_deg": pres, "series": series}
    if args.json:
        print(json.dumps(out, indent=2, allow_nan=False, default=lambda v: None))
        return 0
    print(f"{problem.name}: continuous optimum of the static objective")
    for r, u, c in zip(est.resolutions_deg, est.fmm_values, est.fmm_path_costs, strict=True):
        print(f"  fast marching {r:g} deg: value at start {u:.6g}, its path {c:.6g}")
    p = "not monotone" if not math.isfinite(est.observed_order) else f"{est.observed_order:.3g}"
    for n_, c in zip(est.polish_intervals, est.polish_costs, strict=True):
        print(f"  collocation static N={n_} (the better start of fast marching and the previous N): path {c:.6g}")
    print(f"  fast marching extrapolation {est.fmm_estimate:.6g} +- {est.fmm_error_bar:.4g}")
    print(f"  headline ({est.method}): observed order {p}; estimate {est.estimate:.6g} +- {est.error_bar:.4g} "
          f"({100 * est.error_bar_rel:.2f} %)")
    print(f"  best verified path {est.best_path_cost:.6g} ({est.best_path_source})")
    if est.note:
        print(f"  note: {est.note}")
    if args.plot:
        for label, costs in out["figure"]["series"].items():
            print(f"  {label}: " + ", ".join(f"{r:g} deg {c:.6g}" for r, c in zip(pres, costs, strict=True)))
        print(f"wrote {args.plot}")
    return 0

"""``liftbench perf toppra``: time per path of the TOPP-RA time parameterisation against its grid size.

The path is the one the evaluator times: ``dijkstra``'s path on ``thesis-lift`` (5 deg
lattice; ``--quick``: 10 deg) smoothed by :func:`planners.smoothing.fit_smooth_path` (the
B-spline curve itself), under the scenario's velocity, acceleration and torque limits. For
each number of grid intervals N (``min_gridpoints`` with a grid step too long to matter, so
that N is exactly that number):

* ``liftbench`` -- :func:`dynamics.timing.toppra_trajectory` end to end: the batched torque
  constraint, TOPP-RA, the dense check of every grid interval, the back-off reruns when a
  limit is exceeded between grid points, and the output samples; with the duration found,
  the number of TOPP-RA runs and the measured overshoot of each limit (max over the dense
  samples of |x_j| / x_max_j - 1; <= 0 is within the limits);
* ``toppra-stock`` -- the same path, grid, constraints (Interpolation discretisation) and
  parametriser with toppra's own ``JointTorqueConstraint``, which calls the inverse dynamics
  once per grid point from Python: one ``compute_parameterization``, no dense check, no
  rerun. It is what a toppra user would write; ``speedup_vs_toppra_stock`` compares one
  TOPP-RA run of each (ours: the time of the whole call divided by its number of runs, so
  the check and the output sampling count against us).

Times are the best of several repeats (at least 3, and at least ``MIN_TIME_S`` in total).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

SCENARIO = "thesis-lift"
GRIDPOINTS = (100, 200, 400, 800)
QUICK_GRIDPOINTS = (50, 100)
MIN_TIME_S = 0.5
HUGE_STEP_RAD = 1e6  # so that N = min_gridpoints exactly


def _best_time(fn: Callable[[], Any], min_time_s: float, min_reps: int = 3) -> tuple[Any, float, int]:
    """(last result, best wall time s, repeats) of fn."""
    best, total, reps, out = np.inf, 0.0, 0, None
    while reps < min_reps or total < min_time_s:
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best, total, reps = min(best, dt), total + dt, reps + 1
    return out, best, reps


def smoothed_dijkstra_path(problem: Any, resolution_deg: float) -> tuple[Any, dict[str, Any]]:
    """The B-spline fit of dijkstra's path (the curve, with ``__call__``/``derivative``) and facts about it."""
    from planners.base import Budget, get_planner
    from planners.smoothing import fit_smooth_path

    plan = get_planner("dijkstra", resolution_deg=resolution_deg).plan(problem, Budget(time_limit_s=120))
    if not plan.solved:
        raise RuntimeError(f"dijkstra found no path on {problem.name} at {resolution_deg} deg: {plan.message}")
    res = fit_smooth_path(problem, plan.waypoints)
    if not res.applied:
        raise RuntimeError(f"smoothing kept the raw path: {res.reason}")
    info = {"path": f"dijkstra@{resolution_deg:g}deg + B-spline ({res.status}, "
                    f"{len(res.curve.control_points)} control points)",
            "waypoints": len(plan.waypoints)}
    return res.curve, info


def stock_toppra(problem: Any, curve: Any, gridpoints: np.ndarray) -> dict[str, Any]:
    """One TOPP-RA run with toppra's own per-point ``JointTorqueConstraint`` (see the module docstring)."""
    import toppra.algorithm as talgo
    import toppra.constraint as tc
    from toppra.interpolator import AbstractGeometricPath

    from dynamics.paths import as_joint_path

    jp = as_joint_path(curve)

    class Adapter(AbstractGeometricPath):
        def __call__(self, u: Any, order: int = 0) -> np.ndarray:
            return jp(u) if order == 0 else jp.derivative(u, order)

        @property
        def dof(self) -> int:
            return problem.n

        @property
        def path_interval(self) -> np.ndarray:
            return np.array(jp.domain, dtype=float)

    arm = problem.arm
    interp = tc.DiscretizationType.Interpolation
    cons = [tc.JointVelocityConstraint(np.c_[-problem.qd_max, problem.qd_max]),
            tc.JointAccelerationConstraint(np.c_[-problem.qdd_max, problem.qdd_max], discretization_scheme=interp),
            tc.JointTorqueConstraint(lambda q, qd, qdd: arm.inverse_dynamics(q, qd, qdd),
                                     np.c_[-problem.tau_max, problem.tau_max], np.zeros(problem.n),
                                     discretization_scheme=interp)]
    inst = talgo.TOPPRA(cons, Adapter(), gridpoints=gridpoints, solver_wrapper="seidel",
                        parametrizer="ParametrizeConstAccel")
    inst.compute_parameterization(0.0, 0.0)
    data = inst.problem_data
    sd = np.maximum(np.asarray(data.sd_vec, dtype=float), 0.0)
    ds = np.diff(gridpoints)
    duration = float(np.sum(2 * ds / (sd[:-1] + sd[1:])))
    return {"status": getattr(data.return_code, "name", str(data.return_code)), "duration_s": duration}


def perf_toppra(quick: bool = False) -> list[dict]:
    """Rows: per grid size, ours end to end (with overshoot) and toppra's stock constraint; their ratio."""
    import logging

    from benchmarks.scenarios import load_scenario
    from dynamics.timing import toppra_trajectory

    logging.getLogger("toppra").setLevel(logging.ERROR)
    problem = load_scenario(SCENARIO)
    curve, info = smoothed_dijkstra_path(problem, 10.0 if quick else 5.0)
    min_time = 0.05 if quick else MIN_TIME_S

    def ours(N: int):
        return toppra_trajectory(problem.arm, curve, problem.qd_max, problem.qdd_max, problem.tau_max,
                                 grid_step_rad=HUGE_STEP_RAD, min_gridpoints=N, max_gridpoints=max(N, 4000))

    ours(50)  # imports, first calls
    rows: list[dict] = []
    for N in (QUICK_GRIDPOINTS if quick else GRIDPOINTS):
        res, t_ours, reps = _best_time(lambda N=N: ours(N), min_time)
        grid = res.gridpoints  # None when ours failed before placing a grid: no stock run then
        base = {"section": "toppra", "case": f"{SCENARIO}:N={N}", "gridpoints": N, **info}
        per_run = t_ours / max(res.attempts, 1)
        rows.append({**base, "implementation": "liftbench", "status": res.status.value, "reason": res.reason,
                     "time_s": t_ours, "time_per_run_s": per_run, "repeats": reps, "attempts": res.attempts,
                     "duration_s": res.duration_s, "limit_scale": res.limit_scale,
                     "torque_overshoot": res.torque_overshoot, "velocity_overshoot": res.velocity_overshoot,
                     "acceleration_overshoot": res.acceleration_overshoot, "max_overshoot": res.max_overshoot})
        if grid is not None:
            st, t_st, reps_st = _best_time(lambda grid=grid: stock_toppra(problem, curve, grid), min_time)
            rows.append({**base, "implementation": "toppra-stock", "status": st["status"], "time_s": t_st,
                         "time_per_run_s": t_st, "repeats": reps_st, "attempts": 1,
                         "duration_s": st["duration_s"]})
            rows[-2]["speedup_vs_toppra_stock"] = t_st / per_run
    return rows


def format_toppra(rows: list[dict]) -> str:
    """The toppra section as a table."""
    from benchmarks.perf.common import _fmt

    head = rows[0].get("path", "") if rows else ""
    lines = [f"[toppra] {SCENARIO}, {head}: time per path against grid intervals N",
             f"  {'N':>5} {'implementation':<14} {'time s':>9} {'per run s':>9} {'runs':>4} {'duration s':>10} "
             f"{'tau over':>10} {'qd over':>10} {'qdd over':>10} {'speedup':>8}"]
    for r in rows:
        lines.append(f"  {r['gridpoints']:>5} {r['implementation']:<14} {_fmt(r.get('time_s')):>9} "
                     f"{_fmt(r.get('time_per_run_s')):>9} {_fmt(r.get('attempts')):>4} {_fmt(r.get('duration_s')):>10} "
                     f"{_fmt(r.get('torque_overshoot')):>10} {_fmt(r.get('velocity_overshoot')):>10} "
                     f"{_fmt(r.get('acceleration_overshoot')):>10} {_fmt(r.get('speedup_vs_toppra_stock')):>8}"
                     + (f"  {r['status']}" if r.get("status") not in ("ok", "Ok") else ""))
    lines.append("  speedup = toppra-stock time / our time per TOPP-RA run; overshoot = max |x|/x_max - 1 "
                 "over dense samples (<= 0: within limits)")
    return "\n".join(lines)

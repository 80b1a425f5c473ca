"""One evaluator for every plan: the numbers the benchmark compares.

``METRICS`` is the single declaration of the evaluator's output (name -> dtype, unit,
meaning); the runner's table schema and the README's column list are built from it.
"""

from __future__ import annotations

# name -> (dtype, unit, description). dtype is a pandas dtype string; "str" columns hold
# JSON lists (one value per joint).
METRICS: dict[str, tuple[str, str, str]] = {
    "valid": ("boolean", "", "dense path inside bounds, collision-free and within static torque limits"),
    "static_cost": ("float64", "(N·m)^2·rad",
                    "static objective of the raw path, problem.path_static_cost (subdivided trapezoid)"),
    "static_cost_smoothed": ("float64", "(N·m)^2·rad", "static objective after the B-spline fit"),
    "dynamic_cost_N2m2s": ("float64", "(N·m)^2·s",
                           "integral of tau^T tau dt under the fixed-T law (trajectory planners: their own)"),
    "peak_static_torque_Nm": ("str", "N·m", "per joint, max |static torque| along the path (JSON list)"),
    "peak_dynamic_torque_Nm": ("str", "N·m", "per joint, max |tau| along the fixed-T trajectory (JSON list)"),
    "static_torque_margin": ("float64", "", "min over path and joints of 1 - |tau_static_j| / tau_max_j"),
    "dynamic_torque_margin": ("float64", "", "min over the fixed-T trajectory of 1 - |tau_j| / tau_max_j"),
    "toppra_duration_s": ("float64", "s", "time-optimal duration of the smoothed path under the limits"),
    "joint_path_length_rad": ("float64", "rad", "joint-space arc length of the path"),
    "tip_path_length_m": ("float64", "m", "end-effector path length"),
    "jerk_integral_rad2ps5": ("float64", "rad^2/s^5", "integral of ||dddq||^2 dt under the fixed-T law"),
    "min_clearance_m": ("float64", "m", "smallest arm-obstacle distance along the path (inf: no obstacles)"),
    "optimality_gap": ("float64", "", "static_cost / best known static cost for the problem - 1 (runner)"),
}

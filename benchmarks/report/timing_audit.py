"""Counts that keep the timing columns of a run honest (printed by ``liftbench report``).

:func:`timing_audit` reads a run's ``runs.csv`` frame and counts, over the plans the planners
delivered (status exact or approximate):

- ``nan_without_reason``: rows whose ``dynamic_cost_N2m2s`` or ``dynamic_duration_s`` is missing
  and whose ``timing_reason`` is empty (target: 0, issue 13);
- ``exact_over_limit``: ``exact`` plans with a torque limit exceeded by more than 1e-4 relative
  (``static_torque_margin`` or ``dynamic_torque_margin`` below -1e-4; the dynamic margin is the
  planner's own trajectory for trajectory planners, the ruler's timing otherwise) (target: 0);
- ``unverified``: rows with ``timing_verified`` false; ``infeasible_at_T``: rows with
  ``feasible_at_T`` false (scored at the time-optimal duration instead of T).

The speed and acceleration of a trajectory planner's own trajectory are not columns of runs.csv;
the planner's status is responsible for them (its own dense check).
"""

from __future__ import annotations

from typing import Any

import pandas as pd

LIMIT_TOLERANCE = 1e-4


def timing_audit(runs: pd.DataFrame) -> dict[str, Any]:
    """The counts above (ints), plus ``delivered`` (rows with status exact or approximate) and
    ``examples`` (up to 3 run ids per count)."""
    if len(runs) == 0 or "status" not in runs:
        return {"delivered": 0, "nan_without_reason": 0, "exact_over_limit": 0, "unverified": 0,
                "infeasible_at_T": 0, "examples": {}}
    delivered = runs["status"].isin(["exact", "approximate"])

    def col(name: str, fill: Any) -> pd.Series:
        return runs[name] if name in runs else pd.Series(fill, index=runs.index)

    reason = col("timing_reason", "").fillna("").astype(str).str.strip()
    nan_cost = col("dynamic_cost_N2m2s", float("nan")).isna() | col("dynamic_duration_s", float("nan")).isna()
    masks = {
        "nan_without_reason": delivered & nan_cost & (reason == ""),
        "exact_over_limit": (runs["status"] == "exact")
        & ((col("static_torque_margin", 0.0) < -LIMIT_TOLERANCE) | (col("dynamic_torque_margin", 0.0)
                                                                      < -LIMIT_TOLERANCE)).fillna(False),
        "unverified": delivered & ~col("timing_verified", True).fillna(False).astype(bool),
        "infeasible_at_T": delivered & ~col("feasible_at_T", True).fillna(False).astype(bool),
    }
    out: dict[str, Any] = {"delivered": int(delivered.sum())}
    ids = col("run_id", "")
    examples = {}
    for k, m in masks.items():
        out[k] = int(m.sum())
        if out[k]:
            examples[k] = [str(x) for x in ids[m].head(3)]
    out["examples"] = examples
    return out


def format_timing_audit(audit: dict[str, Any]) -> str:
    """One paragraph for the terminal."""
    line = (f"timing audit over {audit['delivered']} delivered plans: {audit['nan_without_reason']} with a nan "
            f"dynamic cost/duration and no reason (target 0), {audit['exact_over_limit']} exact plans over a "
            f"torque limit by > {LIMIT_TOLERANCE:g} (target 0), {audit['unverified']} timings unverified, "
            f"{audit['infeasible_at_T']} paths not feasible at T (scored at their time-optimal duration)")
    ex = "; ".join(f"{k}: {', '.join(v)}" for k, v in audit.get("examples", {}).items()
                   if k in ("nan_without_reason", "exact_over_limit"))
    return line + (f"\n  e.g. {ex}" if ex else "")

"""Section ``families`` of ``liftbench perf``: drawing a family's scenarios, and the statistics across problems.

Two rows, each an absolute wall time on one core (this process) next to a machine reference
measured in the same run (``reference_s``: static torques and validity of 200 000
configurations of the ``shelf`` scenario, batched), so that a loaded machine shows as a slow
reference:

- ``generate clutter-3r``: :func:`benchmarks.families.generate_family` for 1000 scenarios
  (20 with ``--quick``), feasibility checks included; target < 60 s for 1000;
- ``family statistics``: :func:`benchmarks.report.families.family_tables` on a synthetic
  runs table of 10 000 runs (4 families x 250 problems x 10 planner entries, seeded, with
  failures and ties; 1000 runs with ``--quick``); target < 10 s for 10 000.
"""


from __future__ import annotations

import time

import numpy as np
import pandas as pd

from benchmarks.perf.common import _fmt

GEN_FAMILY = "clutter-3r"
GEN_COUNT = 1000
STATS_RUNS = 10_000


def _reference_s() -> float:
    from benchmarks.scenarios import load_scenario

    p = load_scenario("shelf")
    q = np.random.default_rng(0).uniform(p.q_min, p.q_max, (200_000, p.n))
    t0 = time.perf_counter()
    p.is_valid(q)
    return time.perf_counter() - t0


def synthetic_runs(n_families: int = 4, n_problems: int = 250, n_labels: int = 10, seed: int = 0) -> pd.DataFrame:
    """A runs table (declared columns) of n_families x n_problems x n_labels runs with failures and ties."""
    from benchmarks.tables import RUNS_COLUMNS

    rng = np.random.default_rng(seed)
    n = n_families * n_problems * n_labels
    fam = np.repeat([f"fam{k}" for k in range(n_families)], n_problems * n_labels)
    prob = np.repeat(np.arange(n_families * n_problems), n_labels)
    lab = np.tile(np.arange(n_labels), n_families * n_problems)
    ok = rng.random(n) > 0.1 + 0.05 * lab  # label k fails more often
    base = np.repeat(rng.uniform(10, 1000, n_families * n_problems), n_labels)
    gap = np.where(lab % 3 == 0, 0.0, rng.exponential(0.05, n))  # every third label is optimal: ties
    cost = np.where(ok, base * (1 + gap), np.nan)
    data = {c: pd.Series([None] * n, dtype=col.dtype) for c, col in RUNS_COLUMNS.items()}
    df = pd.DataFrame(data)
    df["run_id"] = [f"r{i}" for i in range(n)]
    df["run_index"] = np.arange(n)
    df["family"] = fam
    df["scenario"] = [f"{f}/{p:04d}" for f, p in zip(fam, prob, strict=True)]
    df["sweep"] = "{}"
    df["label"] = [f"planner{k}" for k in lab]
    df["planner"] = df["label"]
    df["options"] = "{}"
    df["status"] = np.where(ok, "exact", "failed")
    df["valid"] = pd.array(np.where(ok, True, None), dtype="boolean")
    df["static_cost"] = cost
    df["time_s"] = rng.lognormal(0.0, 1.0, n)
    df["time_limit_s"] = 30.0
    return df


def perf_families(quick: bool = False) -> list[dict]:
    """The two rows of the section (see the module docstring)."""
    from benchmarks.families import generate_family, load_family
    from benchmarks.report.families import family_tables

    ref = _reference_s()
    count = 20 if quick else GEN_COUNT
    generate_family(load_family(GEN_FAMILY), 2, 10_000)  # imports and JIT outside the timing
    t0 = time.perf_counter()
    gen = generate_family(load_family(GEN_FAMILY), count, 0)
    gen_s = time.perf_counter() - t0
    rows = [{"section": "families", "case": f"generate {GEN_FAMILY}", "count": count, "wall_time_s": gen_s,
             "per_scenario_ms": 1000 * gen_s / count, "draws": gen.attempts,
             "rejected": sum(gen.rejections.values()), "rejections": gen.rejections,
             "time_for_1000_s": gen_s / count * 1000, "reference_s": ref}]
    n_problems = 25 if quick else STATS_RUNS // 40
    runs = synthetic_runs(4, n_problems, 10)
    t0 = time.perf_counter()
    summary, wins, _ = family_tables(runs)
    st = time.perf_counter() - t0
    rows.append({"section": "families", "case": "family statistics", "runs": len(runs), "wall_time_s": st,
                 "summary_rows": len(summary), "win_rows": len(wins), "time_for_10000_s": st / len(runs) * 10_000,
                 "reference_s": ref})
    return rows


def format_families(rows: list[dict]) -> str:
    lines = ["[families] one core, this process (reference: validity of 200 000 shelf configurations)"]
    for r in rows:
        if r["case"].startswith("generate"):
            lines.append(f"  {r['case']}: {r['count']} scenarios in {_fmt(r['wall_time_s'])} s "
                         f"({_fmt(r['per_scenario_ms'])} ms each; {r['draws']} draws, {r['rejected']} rejected "
                         f"{r['rejections']}); reference {_fmt(r['reference_s'])} s")
        else:
            lines.append(f"  {r['case']}: {r['runs']} runs in {_fmt(r['wall_time_s'])} s "
                         f"({r['summary_rows']} summary rows, {r['win_rows']} win rows); "
                         f"reference {_fmt(r['reference_s'])} s")
    return "\n".join(lines)

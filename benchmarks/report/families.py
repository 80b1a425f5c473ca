"""Statistics across the problems of a family: ``family_summary.csv``, ``family_wins.csv``, ``family_summary.md``.

Per family x planner entry (columns :data:`benchmarks.tables.FAMILY_SUMMARY_COLUMNS`):
success rate over runs with its Wilson interval; the distribution (median, quartiles) over
the solved problems of the gap to the best known cost (the lowest ``static_cost`` of any
successful run on the problem) and, when the runs carry ``continuous_optimum_static_cost``,
to the continuous optimum; the shifted geometric mean of time (a failure counts as its time
limit; shift :data:`TIME_SHIFT_S`), absolute and relative to the fastest entry on each problem;
the geometric mean of the cost relative to the best known cost, a failure counting as
:data:`COST_FAILURE_PENALTY` times it. The win matrix (:data:`benchmarks.tables.FAMILY_WINS_COLUMNS`)
compares cost: A beats B on a problem when both succeed and A's cost is lower beyond a
relative :data:`TIE_RTOL`, or A succeeds and B fails; ties and problems both fail are counted
apart. With ``--plots``, Dolan-Moré performance profiles for cost and time go to
``figures/performance_profile_<family>.png``.

A planner entry's value on a problem is the median over its seeds (cost: inf for a failed
run, so a problem counts as solved when most seeds succeed). Runs of scenario files (no
family) form the group ``(scenarios)``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.report.summary import RunData, problem_keys, reference_costs, success_mask
from benchmarks.stats import (
    median_iqr,
    performance_profile,
    ratios_to_best,
    shifted_geometric_mean,
    wilson_interval,
    win_matrix,
)
from benchmarks.tables import FAMILY_SUMMARY_COLUMNS, FAMILY_WINS_COLUMNS, write_table

TIME_SHIFT_S = 0.1
COST_FAILURE_PENALTY = 10.0
TIE_RTOL = 1e-6
NO_FAMILY = "(scenarios)"
CONTINUOUS_COLUMN = "continuous_optimum_static_cost"


def has_families(runs: pd.DataFrame) -> bool:
    return "family" in runs and bool((runs["family"].fillna("") != "").any())


def _problem_values(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (family, problem, label): median time (failures = time limit) and cost (failures = inf)."""
    ok = success_mask(runs).to_numpy()
    t = runs["time_s"].astype("float64").to_numpy()
    limit = runs["time_limit_s"].astype("float64").to_numpy()
    c = runs["static_cost"].astype("float64").to_numpy()
    fam = runs["family"].fillna("").replace("", NO_FAMILY)
    df = pd.DataFrame({
        "family": fam.to_numpy(), "problem": problem_keys(runs).to_numpy(), "label": runs["label"].to_numpy(),
        "planner": runs["planner"].to_numpy(),
        "time": np.where(ok & np.isfinite(t), t, limit),
        "time_ok": np.where(ok & np.isfinite(t), t, np.inf),
        "cost": np.where(ok & np.isfinite(c), c, np.inf),
    })
    g = df.groupby(["family", "problem", "label"], sort=False)
    out = g[["time", "time_ok", "cost"]].median()
    out["planner"] = g["planner"].first()
    return out.reset_index()


def family_tables(runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, dict[str, Any]]]:
    """(family summary, win matrix rows, family -> profile data) of a runs table (see the module docstring)."""
    runs = runs.reset_index(drop=True)
    pv = _problem_values(runs)
    best = reference_costs(runs)["best_static_cost"]
    cont = None
    if CONTINUOUS_COLUMN in runs:
        cont = runs.groupby(problem_keys(runs))[CONTINUOUS_COLUMN].first().astype("float64")
    ok = success_mask(runs)
    fam_of_run = runs["family"].fillna("").replace("", NO_FAMILY)
    rows, win_rows, profiles = [], [], {}
    for fam in dict.fromkeys(pv["family"]):
        sub = pv[pv["family"] == fam]
        labels = list(dict.fromkeys(sub["label"]))
        problems = list(dict.fromkeys(sub["problem"]))
        T = sub.pivot(index="problem", columns="label", values="time").reindex(index=problems, columns=labels)
        T_ok = sub.pivot(index="problem", columns="label", values="time_ok").reindex(index=problems, columns=labels)
        C = sub.pivot(index="problem", columns="label", values="cost").reindex(index=problems, columns=labels)
        t, t_ok, c = T.to_numpy(float), T_ok.to_numpy(float), C.to_numpy(float)
        b = best.reindex(problems).to_numpy(float)
        known = np.isfinite(b) & (b > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = c / b[:, None]  # inf: failed; NaN: not run, or no best known
        t_ratio = ratios_to_best(t, TIME_SHIFT_S)
        copt = cont.reindex(problems).to_numpy(float) if cont is not None else np.full(len(problems), np.nan)
        wm = win_matrix(c, TIE_RTOL)
        planner_of = sub.groupby("label", sort=False)["planner"].first()
        fr = runs[fam_of_run == fam]
        for j, lab in enumerate(labels):
            g = fr[fr["label"] == lab]
            n, k = len(g), int(ok[g.index].sum())
            lo, hi = wilson_interval(k, n)
            ran = ~np.isnan(c[:, j])
            solved = ran & np.isfinite(c[:, j])
            rk = r[ran & known, j]
            gm, g1, g3 = median_iqr(r[solved & known, j] - 1.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                cg = c[solved, j] / copt[solved] - 1.0
            cm, c1, c3 = median_iqr(cg)
            rows.append({
                "family": fam, "label": lab, "planner": planner_of[lab], "problems": int(ran.sum()), "runs": n,
                "successes": k, "success_rate": k / n if n else math.nan, "success_rate_ci_lo": lo,
                "success_rate_ci_hi": hi, "solved_problems": int(solved.sum()),
                "optimal_fraction": (float(np.mean(rk <= 1.0 + TIE_RTOL)) if rk.size else math.nan),
                "gap_to_best_median": gm, "gap_to_best_q1": g1, "gap_to_best_q3": g3,
                "gap_to_continuous_optimum_median": cm, "gap_to_continuous_optimum_q1": c1,
                "gap_to_continuous_optimum_q3": c3,
                "time_sgm_s": shifted_geometric_mean(t[ran, j], TIME_SHIFT_S),
                "time_sgm_ratio": shifted_geometric_mean(t_ratio[ran, j]),
                "cost_sgm_ratio": (shifted_geometric_mean(np.where(np.isinf(rk), COST_FAILURE_PENALTY, rk))
                                   if rk.size else math.nan),
                "time_shift_s": TIME_SHIFT_S, "cost_failure_penalty": COST_FAILURE_PENALTY,
            })
            for i, opp in enumerate(labels):
                if i == j:
                    continue
                m = int(wm.problems[j, i])
                win_rows.append({
                    "family": fam, "label": lab, "opponent": opp, "problems": m, "wins": int(wm.wins[j, i]),
                    "ties": int(wm.ties[j, i]), "losses": int(wm.losses[j, i]),
                    "both_failed": int(wm.both_failed[j, i]),
                    "win_rate": wm.wins[j, i] / m if m else math.nan, "tie_rate": wm.ties[j, i] / m if m else math.nan,
                    "loss_rate": wm.losses[j, i] / m if m else math.nan,
                })
        profiles[fam] = {"labels": labels, "cost": r[known], "time": ratios_to_best(t_ok)}
    summary = pd.DataFrame(rows, columns=list(FAMILY_SUMMARY_COLUMNS))
    wins = pd.DataFrame(win_rows, columns=list(FAMILY_WINS_COLUMNS))
    return (summary.astype({k: c.dtype for k, c in FAMILY_SUMMARY_COLUMNS.items()}),
            wins.astype({k: c.dtype for k, c in FAMILY_WINS_COLUMNS.items()}), profiles)


# ---------------------------------------------------------------- formatting


def _f(x: Any, fmt: str = "{:.3g}") -> str:
    if x is None or x is pd.NA or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return fmt.format(float(x))


def _pct(x: Any) -> str:
    return _f(x, "{:+.1%}") if not (isinstance(x, float) and math.isfinite(x) and abs(x) < 5e-4) else "+0.0%"


def _rows(summary: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    headers = ["planner", "problems", "success [95% CI]", "optimal", "gap_to_best median [IQR]",
               "gap_to_continuous median", "time SGM s", "time ratio", "cost ratio"]
    body = []
    for _, r in summary.iterrows():
        body.append([
            r["label"], str(r["problems"]),
            f"{_f(r['success_rate'], '{:.0%}')} [{_f(r['success_rate_ci_lo'], '{:.0%}')}, "
            f"{_f(r['success_rate_ci_hi'], '{:.0%}')}]",
            _f(r["optimal_fraction"], "{:.0%}"),
            f"{_pct(r['gap_to_best_median'])} [{_pct(r['gap_to_best_q1'])}, {_pct(r['gap_to_best_q3'])}]",
            _pct(r["gap_to_continuous_optimum_median"]), _f(r["time_sgm_s"]), _f(r["time_sgm_ratio"]),
            _f(r["cost_sgm_ratio"]),
        ])
    return headers, body


NOTE = (f"success = status exact and a valid path (Wilson 95 % interval); optimal = cost within {TIE_RTOL:g} "
        "(relative) of the best any planner found on the problem; gaps: cost / best known - 1 over solved "
        f"problems (median and quartiles); time SGM: shifted geometric mean, shift {TIME_SHIFT_S:g} s, a failure "
        f"counting as its time limit; time ratio: geometric mean of (t + {TIME_SHIFT_S:g}) / (fastest + "
        f"{TIME_SHIFT_S:g}); cost ratio: geometric mean of cost / best known, a failure counting as "
        f"{COST_FAILURE_PENALTY:g}")


def format_family_summary(summary: pd.DataFrame) -> str:
    """The terminal table: one block per family."""
    from benchmarks.report.summary import _text_table

    lines = []
    for fam in dict.fromkeys(summary["family"]):
        headers, body = _rows(summary[summary["family"] == fam])
        lines += ["", f"family {fam}", _text_table(headers, body)]
    return "\n".join([*lines, "", NOTE])


def _win_md(wins: pd.DataFrame, labels: list[str]) -> str:
    from benchmarks.report.summary import _md_table

    body = []
    for a in labels:
        cells = [a]
        for b in labels:
            if a == b:
                cells.append("–")
                continue
            w = wins[(wins["label"] == a) & (wins["opponent"] == b)].iloc[0]
            cells.append(f"{w['wins']}/{w['ties']}/{w['losses']}" + (f" ({w['both_failed']} both failed)"
                                                                       if w["both_failed"] else ""))
        body.append(cells)
    return _md_table(["A \\ B", *labels], body)


def family_markdown(summary: pd.DataFrame, wins: pd.DataFrame, run: RunData | None = None) -> str:
    from benchmarks.report.summary import _md_table

    name = (run.meta.get("suite", {}).get("name") if run is not None else None) or "run"
    out = [f"# Families of `{name}`: statistics across problems", "", NOTE + ".", "",
           "Win matrix: wins/ties/losses of the row's planner against the column's on cost (a success beats a "
           "failure; problems where both fail are counted apart)."]
    for fam in dict.fromkeys(summary["family"]):
        s = summary[summary["family"] == fam]
        headers, body = _rows(s)
        out += ["", f"## {fam}", "", _md_table(headers, body), "", "### Win matrix (cost)", "",
                _win_md(wins[wins["family"] == fam], list(s["label"]))]
    return "\n".join(out) + "\n"


def plot_profiles(profiles: dict[str, dict[str, Any]], fig_dir: Path, fmt: str = "png") -> list[Path]:
    """Dolan-Moré profiles (cost, time) per family; one figure per family."""
    from benchmarks.report.figures import plt, save

    paths = []
    for fam, d in profiles.items():
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for ax, what in zip(axes, ("cost", "time"), strict=True):
            r = np.asarray(d[what], dtype=float)
            taus, rho = performance_profile(r)
            hi = max(2.0, float(taus.max()) * 1.1) if taus.size else 2.0
            for k, lab in enumerate(d["labels"]):
                x = np.concatenate([taus, [hi]])
                y = np.concatenate([rho[k], [rho[k][-1] if rho.shape[1] else 0.0]])
                ax.step(x, y, where="post", label=lab)
            ax.set_xscale("log", base=2)
            ax.set_xlim(1.0, hi)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel(f"tau ({what} / best on the problem)")
            ax.set_ylabel("fraction of problems within tau")
            ax.set_title(f"{fam}: {what} ({r.shape[0]} problems)")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8, loc="lower right")
        safe = re.sub(r"[^A-Za-z0-9._-]+", "-", fam).strip("-") or "scenarios"
        paths.append(save(fig, Path(fig_dir) / f"performance_profile_{safe}.{fmt}"))
    return paths


def write_family_report(run: RunData, plots: bool = False, fmt: str = "png") -> list[Path]:
    """Write family_summary.csv / .md and family_wins.csv (and with ``plots`` the profiles) if the run has families."""
    if not has_families(run.runs):
        return []
    summary, wins, profiles = family_tables(run.runs)
    d = Path(run.dir)
    write_table(d / "family_summary.csv", FAMILY_SUMMARY_COLUMNS, summary)
    write_table(d / "family_wins.csv", FAMILY_WINS_COLUMNS, wins)
    md = d / "family_summary.md"
    tmp = md.with_name(md.name + ".tmp")
    tmp.write_text(family_markdown(summary, wins, run), encoding="utf-8")
    tmp.replace(md)
    paths = [d / "family_summary.csv", d / "family_wins.csv", md]
    if plots:
        paths += plot_profiles(profiles, d / "figures", fmt)
    return paths

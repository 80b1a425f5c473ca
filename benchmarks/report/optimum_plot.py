"""The figure of path optimality against resolution: lattices (full, extended), fast marching, continuous optimum."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any


def plot_cost_vs_resolution(path: str | Path, resolutions_deg: list[float], series: dict[str, list[float]],
                            estimate: Any, title: str = "") -> Path:
    """Static cost, (N·m)^2·rad, against resolution (degrees, finest on the right) with the estimate's band.

    Args:
        series: label -> costs at ``resolutions_deg`` (nan where the planner failed).
        estimate: a :class:`benchmarks.optimum.OptimumEstimate` (its ``estimate`` and ``error_bar``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (label, costs), marker in zip(series.items(), "osd^v", strict=False):
        ax.plot(resolutions_deg, costs, marker=marker, label=label)
    est, bar = float(estimate.estimate), float(estimate.error_bar)
    if math.isfinite(est):
        ax.axhline(est, color="k", lw=1, label=f"continuous optimum (estimate) {est:.5g}")
        if math.isfinite(bar):
            ax.axhspan(est - bar, est + bar, color="k", alpha=0.12, label=f"band +- {bar:.3g}")
    best = float(getattr(estimate, "best_path_cost", math.nan))
    if math.isfinite(best):
        ax.axhline(best, color="g", lw=1, ls="--", label=f"best verified path {best:.5g}")
    ax.set_xlabel("resolution, deg")
    ax.set_ylabel("static cost, (N·m)²·rad")
    ax.invert_xaxis()
    ax.set_title(title or "static cost against resolution")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out

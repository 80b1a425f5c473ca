"""Figure helpers shared by every picture: the Agg backend, saving by suffix, log axes, panel grids."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

FORMATS = ("png", "svg", "pdf")


def save(fig: plt.Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write a figure (format from the file suffix: png, svg, pdf), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def _log_axis(ax: plt.Axes, which: str = "x") -> None:
    """Log scale with plain-number labels at 1, 2, 5 x 10^k (no crowded minor labels)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    lo, hi = ax.get_xlim() if which == "x" else ax.get_ylim()
    decades = np.log10(hi / lo) if lo > 0 and hi > 0 else 3.0
    subs = (
        tuple(float(k) for k in range(1, 10))
        if decades < 1.0
        else ((1.0, 2.0, 5.0) if decades < 2.5 else (1.0,))
    )
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _panel_grid(
    n: int, ncols: int = 3, w: float = 4.6, h: float = 4.2, **kw: Any
) -> tuple[plt.Figure, np.ndarray]:
    ncols = max(1, min(ncols, n))
    nrows = max(1, math.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False, **kw)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes

"""Small, distribution-free statistics for benchmark tables.

- :func:`median_ci`: the sample median with the order-statistic (binomial) confidence
  interval for the population median: [x_(k), x_(n-k+1)] with the largest k such that
  P(k <= B <= n-k) >= confidence, B ~ Binomial(n, 1/2). No assumption on the shape of
  the distribution (planner run times are skewed, costs often bimodal).
- :func:`wilson_interval`: the Wilson score interval of a success rate, which stays
  inside [0, 1] and behaves at 0 and n successes (the normal interval does not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as _sps


@dataclass(frozen=True)
class MedianCI:
    """A median and its confidence interval (NaN where not defined).

    Attributes:
        median: sample median (NaN for an empty sample).
        lo, hi: interval bounds; NaN when the sample is too small for the requested
            confidence (n < 6 at 95 %), except that a sample whose values are all equal
            (a deterministic planner) gets [v, v].
        n: number of finite values used.
        coverage: the interval's exact coverage probability (>= confidence), NaN when
            no interval is given.
    """

    median: float
    lo: float
    hi: float
    n: int
    coverage: float


def median_ci(values, confidence: float = 0.95) -> MedianCI:
    """Median of the finite entries of ``values`` with the order-statistic CI.

    Args:
        values: 1-D array-like of floats; NaN and inf entries are ignored.
        confidence: two-sided confidence level in (0, 1).
    """
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    x = np.asarray(values, dtype=float).ravel()
    x = np.sort(x[np.isfinite(x)])
    n = int(x.size)
    nan = float("nan")
    if n == 0:
        return MedianCI(nan, nan, nan, 0, nan)
    med = float(np.median(x))
    k = median_ci_rank(n, confidence)
    if k is None:
        if x[0] == x[-1]:
            return MedianCI(med, float(x[0]), float(x[-1]), n, nan)
        return MedianCI(med, nan, nan, n, nan)
    coverage = 1.0 - 2.0 * float(_sps.binom.cdf(k - 1, n, 0.5))
    return MedianCI(med, float(x[k - 1]), float(x[n - k]), n, coverage)


def median_ci_rank(n: int, confidence: float = 0.95) -> int | None:
    """The largest 1-based rank k with P(k <= B <= n - k) >= confidence, or None if even k = 1 fails."""
    best = None
    for k in range(1, n // 2 + 1):
        if 1.0 - 2.0 * float(_sps.binom.cdf(k - 1, n, 0.5)) >= confidence:
            best = k
        else:
            break
    return best


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion; (nan, nan) when n == 0."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return float("nan"), float("nan")
    z = float(_sps.norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)

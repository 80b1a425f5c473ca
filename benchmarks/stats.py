"""Small, distribution-free statistics for benchmark tables.

- :func:`median_ci`: the sample median with the order-statistic (binomial) confidence
  interval for the population median: [x_(k), x_(n-k+1)] with the largest k such that
  P(k <= B <= n-k) >= confidence, B ~ Binomial(n, 1/2). No assumption on the shape of
  the distribution (planner run times are skewed, costs often bimodal).
- :func:`wilson_interval`: the Wilson score interval of a success rate, which stays
  inside [0, 1] and behaves at 0 and n successes (the normal interval does not).

Across problems (a matrix ``values[p, s]``: problem p, solver s; ``inf`` = s failed on p,
``NaN`` = s did not run on p):

- :func:`shifted_geometric_mean`: exp(mean log(x + shift)) - shift, the mean of
  qpbenchmark and of the MIP benchmarks, robust to a few huge values and, through the
  shift, to tiny ones;
- :func:`ratios_to_best`: (x + shift) / (min over solvers + shift) per problem;
- :func:`performance_profile`: Dolan & Moré (2002), rho_s(tau) = the fraction of problems
  on which solver s is within a factor tau of the best;
- :func:`win_matrix`: on how many problems solver A is strictly better than B, with ties
  and problems that both fail counted apart;
- :func:`median_iqr`: median and quartiles of the finite entries.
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


def shifted_geometric_mean(values, shift: float = 0.0) -> float:
    """exp(mean(log(x + shift))) - shift over the finite entries of ``values`` (NaN if none).

    Raises ValueError when an entry is <= -shift (the logarithm is not defined).
    """
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    if np.any(x + shift <= 0):
        raise ValueError(f"shifted geometric mean needs x + shift > 0, got min x {x.min():g}, shift {shift:g}")
    return float(np.exp(np.mean(np.log(x + shift))) - shift)


def ratios_to_best(values, shift: float = 0.0) -> np.ndarray:
    """(x[p, s] + shift) / (min_s x[p, s] + shift), shape (P, S).

    The minimum is over the finite entries of each row; ``inf`` entries (failures) stay
    ``inf``, ``NaN`` (not run) stays ``NaN``; a row without a finite entry is all ``inf``
    where it had ``inf``.
    """
    x = np.asarray(values, dtype=float)
    fin = np.where(np.isfinite(x), x, np.inf)
    best = fin.min(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (x + shift) / (best + shift)
    r[np.isinf(x)] = np.inf
    r[np.isnan(x)] = np.nan
    return r


def performance_profile(ratios, taus=None) -> tuple[np.ndarray, np.ndarray]:
    """Dolan-Moré performance profiles of a (P, S) matrix of ratios to the best (>= 1; inf/NaN = failed).

    Returns:
        (taus (T,), rho (S, T)) with rho[s, t] = |{p : ratios[p, s] <= taus[t]}| / P. Default
        taus: 1 and every finite ratio, sorted and unique (the profile's steps).
    """
    r = np.asarray(ratios, dtype=float)
    P = r.shape[0]
    r = np.where(np.isnan(r), np.inf, r)
    if taus is None:
        fin = r[np.isfinite(r)]
        taus = np.unique(np.concatenate([[1.0], fin]))
    taus = np.asarray(taus, dtype=float)
    if P == 0:
        return taus, np.zeros((r.shape[1], taus.size))
    rho = (r.T[:, :, None] <= taus[None, None, :]).sum(axis=1) / P
    return taus, rho


@dataclass(frozen=True)
class WinMatrix:
    """Pairwise comparison of S solvers over problems; entry [a, b] is about a against b.

    Attributes:
        wins: problems where a is strictly better than b (both succeed and a's value is
            lower beyond the tolerance, or a succeeds and b fails).
        ties: both succeed within the tolerance.
        losses: wins of b over a (= wins.T).
        both_failed: neither succeeds.
        problems: problems where both ran.
    """

    wins: np.ndarray
    ties: np.ndarray
    losses: np.ndarray
    both_failed: np.ndarray
    problems: np.ndarray


def win_matrix(values, rtol: float = 1e-6) -> WinMatrix:
    """The win matrix of a (P, S) matrix of values to minimise (inf = failed, NaN = not run).

    Two finite values tie when |a - b| <= rtol * max(|a|, |b|); a success beats a failure.
    """
    x = np.asarray(values, dtype=float)
    ran = ~np.isnan(x)
    ok = np.isfinite(x)
    a, b = x[:, :, None], x[:, None, :]
    both = ran[:, :, None] & ran[:, None, :]
    both_ok = ok[:, :, None] & ok[:, None, :]
    with np.errstate(invalid="ignore"):
        tie = both_ok & (np.abs(a - b) <= rtol * np.maximum(np.abs(a), np.abs(b)))
        better = both_ok & ~tie & (a < b)
    better |= both & ok[:, :, None] & ~ok[:, None, :]
    failed = both & ~ok[:, :, None] & ~ok[:, None, :]
    wins = better.sum(axis=0)
    return WinMatrix(wins=wins, ties=tie.sum(axis=0), losses=wins.T.copy(), both_failed=failed.sum(axis=0),
                     problems=both.sum(axis=0))


def median_iqr(values) -> tuple[float, float, float]:
    """(median, 25th, 75th percentile) of the finite entries (linear interpolation); NaNs if none."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return float(med), float(q1), float(q3)

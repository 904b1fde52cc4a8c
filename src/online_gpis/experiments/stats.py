"""The statistics of the tables: Wilson score intervals for success rates, t-intervals for
step counts, and McNemar's exact test for two methods or variants on the same seeds."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return float(stats.norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``k / n``.

    With ``p = k / n`` and ``z`` the two-sided normal quantile,
    ``(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)``.

    Args:
        k: successes, ``0 <= k <= n``.
        n: trials.
        confidence: two-sided coverage, e.g. 0.95.

    Returns:
        ``(lo, hi)`` in [0, 1]; ``(nan, nan)`` when ``n == 0``.
    """
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return (math.nan, math.nan)
    z = _z(confidence)
    p = k / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n))
    # At k = 0 (k = n) the lower (upper) bound is exactly 0 (1); avoid rounding residue.
    lo = 0.0 if k == 0 else max(0.0, center - half)
    hi = 1.0 if k == n else min(1.0, center + half)
    return (lo, hi)


def t_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and t-distribution confidence half-width of ``values``.

    ``half = t_{(1+c)/2, n-1} · s / sqrt(n)`` with ``s`` the sample standard deviation (ddof 1).

    Args:
        values: ``(n,)`` samples.
        confidence: two-sided coverage, e.g. 0.95.

    Returns:
        ``(mean, half_width)``; ``(nan, nan)`` for no values and ``(x, nan)`` for one.
    """
    _z(confidence)  # validates
    x = np.asarray(list(values), dtype=float)
    n = x.size
    if n == 0:
        return (math.nan, math.nan)
    mean = float(x.mean())
    if n == 1:
        return (mean, math.nan)
    s = float(x.std(ddof=1))
    t = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1))
    return (mean, t * s / math.sqrt(n))


def mcnemar_p(n_a: int, n_b: int) -> float:
    """McNemar's exact two-sided p from the discordant counts of a paired comparison.

    ``n_a`` pairs (seeds) where only A succeeded, ``n_b`` where only B did; under the null each
    discordant pair goes either way with probability 1/2, so p is the two-sided binomial
    ``P(|X - m/2| >= |n_a - m/2|)``, ``X ~ B(m = n_a + n_b, 1/2)``; 1 when there are none.
    """
    if n_a < 0 or n_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {n_a}, {n_b}")
    if n_a + n_b == 0:
        return 1.0
    return float(stats.binomtest(n_a, n_a + n_b, 0.5).pvalue)

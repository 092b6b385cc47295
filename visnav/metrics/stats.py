"""Confidence intervals for the headline comparisons of the reports.

Examples
--------
>>> lo, hi = wilson_interval(13, 20)
>>> round(lo, 3), round(hi, 3)
(0.433, 0.819)
>>> overlap = proportions_differ(13, 20, 11, 20)
>>> overlap
False
"""

from __future__ import annotations

import math

__all__ = ["wilson_interval", "clopper_pearson_interval", "proportions_differ", "bootstrap_mean_interval"]


def _check_counts(k: int, n: int) -> None:
    if isinstance(k, bool) or isinstance(n, bool) or int(k) != k or int(n) != n:
        raise ValueError(f"k and n must be whole numbers, got k={k!r}, n={n!r}")
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a success rate of ``k`` in ``n`` trials.

    Parameters
    ----------
    k, n : int
        Successes and trials, ``0 <= k <= n``.
    level : float
        Coverage, in (0, 1).

    Returns
    -------
    (low, high) : tuple of float
        Bounds in [0, 1]; ``(0, 1)`` when ``n`` is 0 (no trials, no information).
    """
    _check_counts(k, n)
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if n == 0:
        return 0.0, 1.0
    from scipy import stats

    z = float(stats.norm.ppf(0.5 + level / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def clopper_pearson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) binomial interval for ``k`` successes in ``n`` trials."""
    _check_counts(k, n)
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if n == 0:
        return 0.0, 1.0
    from scipy import stats

    a = 1 - level
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def proportions_differ(k1: int, n1: int, k2: int, n2: int, level: float = 0.95) -> bool:
    """True when the two rates' Wilson intervals do not overlap (a conservative test)."""
    lo1, hi1 = wilson_interval(k1, n1, level)
    lo2, hi2 = wilson_interval(k2, n2, level)
    return lo1 > hi2 or lo2 > hi1


def bootstrap_mean_interval(values, level: float = 0.95, n_resamples: int = 2000,
                            seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval for the mean of ``values`` (resampled with replacement).

    Parameters
    ----------
    values : array_like, shape (n,)
        One number per unit resampled (e.g. a per-frame IoU difference); NaN not allowed.
    level : float
        Coverage, in (0, 1).
    n_resamples : int
        Bootstrap resamples.
    seed : int
        Seed of the resampling (``numpy.random.default_rng``).

    Returns
    -------
    (low, high) : tuple of float
        Equal to the single value when ``n == 1``.
    """
    import numpy as np

    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or not np.isfinite(v).all():
        raise ValueError(f"bootstrap_mean_interval needs at least one finite value, got {v.size} "
                         f"values of which {int((~np.isfinite(v)).sum())} are not finite")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be at least 1, got {n_resamples!r}")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(n_resamples, v.size))].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))

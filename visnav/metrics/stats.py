"""Confidence intervals for the headline comparisons of the reports.

Examples
--------
>>> lo, hi = wilson_interval(13, 20)
>>> round(lo, 3), round(hi, 3)
(0.433, 0.819)
>>> overlap = proportions_differ(13, 20, 11, 20)
>>> overlap
False
>>> round(mcnemar_exact(2, 10), 4)  # 2 pairs one way, 10 the other
0.0386
>>> interval_verdict(0.01, 0.05), interval_verdict(-0.02, 0.03)
('higher', 'not distinguishable')
"""

from __future__ import annotations

import math

__all__ = ["wilson_interval", "clopper_pearson_interval", "proportions_differ", "bootstrap_mean_interval",
           "paired_bootstrap_interval", "binomial_test", "sign_test", "mcnemar_exact", "interval_verdict"]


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


def _finite_1d(values, what: str):
    import numpy as np

    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or not np.isfinite(v).all():
        raise ValueError(f"{what} needs at least one finite value, got {v.size} values of which "
                         f"{int((~np.isfinite(v)).sum())} are not finite")
    return v


def paired_bootstrap_interval(a, b, level: float = 0.95, n_resamples: int = 2000,
                              seed: int = 0) -> tuple[float, float, float]:
    """Mean of the paired differences ``a - b`` and its percentile bootstrap interval.

    The pairs are resampled together (one unit, e.g. a frame or a scene, per pair), so
    what the two share cancels.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        The two measurements of each unit, in the same order; finite.
    level, n_resamples, seed
        As :func:`bootstrap_mean_interval`.

    Returns
    -------
    (mean, low, high) : tuple of float
        ``low == high == mean`` when ``n == 1``.
    """
    va, vb = _finite_1d(a, "paired_bootstrap_interval"), _finite_1d(b, "paired_bootstrap_interval")
    if va.shape != vb.shape:
        raise ValueError(f"paired_bootstrap_interval needs as many values in a as in b, got {va.size} and {vb.size}")
    d = va - vb
    lo, hi = bootstrap_mean_interval(d, level=level, n_resamples=n_resamples, seed=seed)
    return float(d.mean()), lo, hi


def binomial_test(k: int, n: int, p: float = 0.5) -> float:
    """Two-sided exact binomial p-value of ``k`` successes in ``n`` trials at rate ``p``.

    The p-value sums the probabilities of every outcome no more likely than ``k`` (the
    usual exact definition); 1 when ``n`` is 0.
    """
    _check_counts(k, n)
    if not 0 < p < 1:
        raise ValueError(f"p must be in (0, 1), got {p!r}")
    if n == 0:
        return 1.0
    from scipy import stats

    return float(stats.binomtest(int(k), int(n), p).pvalue)


def sign_test(n_positive: int, n_negative: int) -> float:
    """Two-sided exact sign test: p-value of ``n_positive`` against ``n_negative`` paired
    differences under no difference (ties are left out before calling)."""
    _check_counts(n_positive, n_positive + n_negative)
    _check_counts(n_negative, n_positive + n_negative)
    return binomial_test(n_positive, n_positive + n_negative, 0.5)


def mcnemar_exact(b: int, c: int) -> float:
    """Exact McNemar test for a paired comparison of two success rates.

    Parameters
    ----------
    b, c : int
        Discordant pairs: units where only the first method succeeded (``b``) and where
        only the second did (``c``). Units where both or neither succeeded carry no
        information about the difference.

    Returns
    -------
    float
        Two-sided p-value (the sign test on the discordant pairs); 1 when ``b + c`` is 0.
    """
    return sign_test(b, c)


def interval_verdict(low: float, high: float, above: str = "higher", below: str = "lower",
                     zero: float = 0.0) -> str:
    """A verdict word from an interval of a difference: ``above`` when the whole interval
    lies above ``zero``, ``below`` when it lies below, otherwise ``"not distinguishable"``."""
    if not (math.isfinite(low) and math.isfinite(high)) or low > high:
        raise ValueError(f"interval must be finite with low <= high, got ({low!r}, {high!r})")
    if low > zero:
        return above
    if high < zero:
        return below
    return "not distinguishable"

"""Paired comparison of two methods' successes on the same trials (McNemar's exact test).

When two methods run on the same trials (two pipelines driving the same worlds), the
trials both pass or both fail say nothing about which is better; only the discordant
ones do. Under the null hypothesis that the methods are equally good, each discordant
trial is a fair coin, so the exact test is a two-sided binomial test of the number
won by one method among the discordant trials.

Examples
--------
>>> r = mcnemar_exact([1, 1, 1, 0, 1, 1, 1, 1], [1, 0, 0, 0, 0, 0, 0, 1])
>>> r.a_only, r.b_only, round(r.p_value, 4)
(5, 0, 0.0625)
>>> paired_verdict(r)
'undecidable'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PairedComparison", "mcnemar_exact", "min_discordant_to_decide", "paired_verdict"]


@dataclass(frozen=True)
class PairedComparison:
    """The outcome of :func:`mcnemar_exact`.

    Attributes
    ----------
    n : int
        Paired trials.
    a_only, b_only : int
        Trials only ``a`` passed, and only ``b`` passed (the discordant ones).
    both, neither : int
    difference : float
        ``(a_only - b_only) / n``: the success rate of ``a`` minus that of ``b``.
    p_value : float
        Two-sided exact p-value (1 when there is no discordant trial).
    level : float
        The test's confidence level (a difference is decided when ``p_value < 1 - level``).
    """

    n: int
    a_only: int
    b_only: int
    both: int
    neither: int
    difference: float
    p_value: float
    level: float

    @property
    def discordant(self) -> int:
        """Trials the two methods disagree on."""
        return self.a_only + self.b_only

    @property
    def decidable(self) -> bool:
        """Whether the discordant trials are enough for the test to reject at all (even
        all of them won by one method), see :func:`min_discordant_to_decide`."""
        return self.discordant >= min_discordant_to_decide(self.level)


def _binom_two_sided(k: int, n: int) -> float:
    """Two-sided exact p-value of ``k`` successes in ``n`` fair-coin trials (doubled tail)."""
    if n == 0:
        return 1.0
    k = min(k, n - k)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def min_discordant_to_decide(level: float = 0.95) -> int:
    """The fewest discordant trials at which McNemar's exact test can reject at ``level``
    (when one method wins all of them): 6 at 0.95."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    m = 1
    while _binom_two_sided(0, m) >= 1.0 - level:
        m += 1
    return m


def mcnemar_exact(a, b, level: float = 0.95) -> PairedComparison:
    """McNemar's exact test of two methods' successes on the same trials.

    Parameters
    ----------
    a, b : (n,) array_like of bool
        Success of each method on each trial, in the same trial order.
    level : float
        Confidence level, in (0, 1).

    Returns
    -------
    PairedComparison
    """
    x = np.asarray(a)
    y = np.asarray(b)
    if x.ndim != 1 or y.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"a and b must be 1-D and of the same length, got shapes {x.shape} and {y.shape}")
    for name, v in (("a", x), ("b", y)):
        if v.dtype != bool and not np.isin(v, (0, 1)).all():
            raise ValueError(f"{name} must hold successes as booleans or 0/1, got values {np.unique(v)[:5]}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    x, y = x.astype(bool), y.astype(bool)
    a_only, b_only = int(np.sum(x & ~y)), int(np.sum(~x & y))
    n = int(len(x))
    return PairedComparison(n, a_only, b_only, int(np.sum(x & y)), int(np.sum(~x & ~y)),
                            (a_only - b_only) / n if n else 0.0,
                            _binom_two_sided(a_only, a_only + b_only), float(level))


def paired_verdict(result: PairedComparison) -> str:
    """``"a better"`` / ``"b better"`` when the test rejects at its level; else
    ``"undecidable"`` when too few trials are discordant for it ever to reject, and
    ``"not distinguishable"`` otherwise."""
    if result.p_value < 1.0 - result.level:
        return "a better" if result.a_only > result.b_only else "b better"
    return "undecidable" if not result.decidable else "not distinguishable"

import numpy as np
import pytest

from visnav.metrics.paired import mcnemar_exact, min_discordant_to_decide, paired_verdict


def test_exact_p_value_is_the_doubled_binomial_tail():
    # 8 discordant worlds, 7 won by a: p = 2 * (C(8,0) + C(8,1)) / 2^8 = 18 / 256.
    a = np.array([1] * 7 + [0] + [1] * 10 + [0] * 5, bool)
    b = np.array([0] * 7 + [1] + [1] * 10 + [0] * 5, bool)
    r = mcnemar_exact(a, b)
    assert (r.a_only, r.b_only, r.both, r.neither, r.n) == (7, 1, 10, 5, 23)
    assert r.p_value == pytest.approx(18 / 256, rel=1e-12)
    assert r.difference == pytest.approx(6 / 23)
    assert paired_verdict(r) == "not distinguishable"  # 0.07 > 0.05, though 8 discordant could decide


def test_verdicts_each_reachable():
    ones, zeros = np.ones(20, bool), np.zeros(20, bool)
    assert paired_verdict(mcnemar_exact(ones, zeros)) == "a better"
    assert paired_verdict(mcnemar_exact(zeros, ones)) == "b better"
    few = np.array([1, 1, 1, 0, 0], bool)
    assert paired_verdict(mcnemar_exact(few, np.zeros(5, bool))) == "undecidable"
    assert mcnemar_exact(ones, ones).p_value == 1.0  # no discordant trial: no evidence either way
    assert paired_verdict(mcnemar_exact(ones, ones)) == "undecidable"


def test_min_discordant_to_decide():
    # All of m discordant trials won by one side: p = 2 / 2^m; below 0.05 from m = 6 (0.03125).
    assert min_discordant_to_decide(0.95) == 6
    assert min_discordant_to_decide(0.99) == 8


@pytest.mark.parametrize("a, b, match", [
    ([1, 0], [1], "same length"),
    ([[1, 0]], [[1, 0]], "1-D"),
    ([1, 2], [1, 0], "booleans or 0/1"),
])
def test_bad_input(a, b, match):
    with pytest.raises(ValueError, match=match):
        mcnemar_exact(a, b)

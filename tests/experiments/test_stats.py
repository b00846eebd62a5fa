"""The nested bootstrap of :mod:`o2o_select.experiments.stats`, against hand-computed values."""

import math

import pytest

from o2o_select.core.errors import O2OError
from o2o_select.experiments.stats import nested_bootstrap_mean_ci


def test_one_value_per_group_is_the_bootstrap_over_groups():
    # Two draws from {1, 3}: a mean of 1, 2 or 3 with probability 1/4, 1/2, 1/4, so the
    # 2.5 % and 97.5 % percentiles are 1 and 3.
    point, lo, hi = nested_bootstrap_mean_ci([[1.0], [3.0]], reps=4000, rng=0)
    assert point == 2.0
    assert (lo, hi) == (1.0, 3.0)


def test_one_group_resamples_its_members():
    # Two draws from {0, 4}: 0, 2 or 4 with probability 1/4, 1/2, 1/4.
    assert nested_bootstrap_mean_ci([[0.0, 4.0]], reps=4000, rng=1) == (2.0, 0.0, 4.0)


def test_two_levels_by_hand():
    # Slots take group A = [0, 4] or B = [2] with probability 1/2 each; A's resampled mean
    # is 0, 2, 4 w.p. 1/4, 1/2, 1/4.  P(overall 0) = (1/8)^2 = 1.6 % < 2.5 %, and
    # P(overall <= 1) = 1/64 + 2 (1/8)(1/4) + 2 (1/8)(1/2) = 20 %, so the interval is [1, 3].
    point, lo, hi = nested_bootstrap_mean_ci([[0.0, 4.0], [2.0]], reps=20000, rng=2)
    assert point == 2.0
    assert (lo, hi) == (1.0, 3.0)


def test_the_point_is_a_mean_of_group_means_not_of_members():
    point, _, _ = nested_bootstrap_mean_ci([[0.0, 0.0, 0.0], [6.0]], reps=10, rng=0)
    assert point == 3.0  # the members' mean would be 1.5


def test_no_spread_gives_no_interval():
    for groups in ([[5.0]], [[2.0, 2.0], [2.0]]):
        point, lo, hi = nested_bootstrap_mean_ci(groups, rng=0)
        assert point == groups[0][0] and math.isnan(lo) and math.isnan(hi)


def test_a_seed_fixes_the_interval():
    g = [[1.1, 5.3, 2.7], [7.9], [3.2, 4.4]]
    assert nested_bootstrap_mean_ci(g, rng=3) == nested_bootstrap_mean_ci(g, rng=3)
    # 50 replications: the percentiles interpolate, so another draw moves them.
    assert nested_bootstrap_mean_ci(g, 50, rng=3) != nested_bootstrap_mean_ci(g, 50, rng=4)


@pytest.mark.parametrize(
    ("groups", "kw", "msg"),
    [
        ([], {}, "at least one group"),
        ([[1.0], []], {}, "group 1 is empty"),
        ([[1.0, float("nan")]], {}, "group 0 has a non-finite"),
        ([[1.0]], {"alpha": 1.5}, "alpha"),
        ([[1.0]], {"reps": 0}, "reps"),
    ],
)
def test_bad_input_is_refused(groups, kw, msg):
    with pytest.raises(O2OError, match=msg):
        nested_bootstrap_mean_ci(groups, rng=0, **kw)

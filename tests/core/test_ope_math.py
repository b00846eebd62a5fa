"""Value bounds, the bounded score and the OPE confidence report (hand-computed values)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o2o_select.core.errors import O2OError
from o2o_select.core.ope import bounded_score, ranking_confidence, spearman, value_bounds


def test_value_bounds_hand_computed():
    # rewards in [-1, 2.5], gamma 0.99: [-1 / 0.01, 2.5 / 0.01]
    assert value_bounds(-1.0, 2.5, 0.99) == pytest.approx((-100.0, 250.0))
    # non-negative rewards: an episode may terminate at once, so 0 is attainable
    assert value_bounds(0.5, 2.0, 0.5) == pytest.approx((0.0, 4.0))
    assert value_bounds(-3.0, -1.0, 0.9) == pytest.approx((-30.0, 0.0))
    for bad in ((1.0, 0.0, 0.9), (0.0, 1.0, 1.0), (0.0, math.inf, 0.9), (0.0, 1.0, -0.1)):
        with pytest.raises(O2OError):
            value_bounds(*bad)


def test_bounded_score_ranks_out_of_range_last():
    lo, hi = 0.0, 250.0
    assert bounded_score(120.0, lo, hi) == 120.0
    assert bounded_score(250.0, lo, hi) == 250.0
    assert bounded_score(300.0, lo, hi) == -50.0  # 50 above hi -> 50 below lo
    assert bounded_score(8e5, lo, hi) == pytest.approx(-(8e5 - 250.0))
    assert bounded_score(-10.0, lo, hi) == -10.0
    assert bounded_score(math.nan, lo, hi) == -math.inf
    ests = [60.0, 3e4, 300.0, 10.0]
    order = sorted(range(4), key=lambda i: -bounded_score(ests[i], lo, hi))
    assert order == [0, 3, 2, 1]


def test_spearman_hand_computed():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # d = (0, -1, 1): rho = 1 - 6 * 2 / (3 * 8) = 0.5
    assert spearman([1, 2, 3], [1, 3, 2]) == pytest.approx(0.5)
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))


def test_ranking_confidence_clear_and_ambiguous():
    rng = np.random.default_rng(0)
    s = 200
    clear = [rng.normal(100, 5, (1, s)), rng.normal(50, 5, (1, s)), rng.normal(3e4, 5, (1, s))]
    rep = ranking_confidence(["a", "b", "c"], clear, (0.0, 250.0), resamples=300, seed=1)
    assert rep.top == "a" and rep.p_top_stable == 1.0
    assert rep.n_out_of_range == 1 and not rep.candidates[2].in_range
    assert rep.candidates[2].score < rep.candidates[1].score
    lo, hi = rep.candidates[0].interval
    assert lo < rep.candidates[0].estimate < hi and hi - lo < 2.0  # ~ 2 * 1.96 * 5 / sqrt(200)
    assert any("outside the attainable range" in w for w in rep.warnings) and not rep.trusted
    tied = [rng.normal(100, 20, (1, s)), rng.normal(100, 20, (1, s))]
    rep2 = ranking_confidence(["a", "b"], tied, (0.0, 250.0), resamples=300, seed=1)
    assert rep2.p_top_stable < 0.9
    assert sum(c.p_top for c in rep2.candidates) == pytest.approx(1.0)
    # members disagreeing widely make the top unstable even with many states
    ens = [np.array([[90.0] * s, [130.0] * s]), np.array([[105.0] * s, [106.0] * s])]
    rep3 = ranking_confidence(["a", "b"], ens, (0.0, 250.0), resamples=400, seed=2)
    assert rep3.sources == ("initial states", "ensemble members")
    assert 0.3 < rep3.candidates[0].p_top < 0.7
    d = rep3.to_dict()
    assert d["top"] == rep3.top and len(d["candidates"]) == 2


def test_ranking_confidence_refuses_bad_input():
    with pytest.raises(O2OError, match="names"):
        ranking_confidence(["a"], [], (0.0, 1.0))
    with pytest.raises(O2OError, match="same S"):
        ranking_confidence(["a", "b"], [np.ones((1, 3)), np.ones((1, 4))], (0.0, 1.0))
    with pytest.raises(O2OError, match="non-finite"):
        ranking_confidence(["a"], [np.array([[np.nan]])], (0.0, 1.0))

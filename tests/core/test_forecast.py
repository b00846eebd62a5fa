import warnings

import numpy as np
import pytest

from o2o_select.core.errors import ForecastFallbackWarning, O2OError
from o2o_select.core.forecast import (
    AR,
    ARCH,
    GARCH,
    ConstantVariance,
    Forecaster,
    ar_spectral_radius,
    fallback_ucb,
    forecaster_from_name,
    max_ucb,
    percentile_ucb,
)


def test_percentile_ucb_hand_computed():
    # 5 paths, 2 steps.  numpy linear percentile: position q/100*(R-1).
    paths = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0]])
    # 95th: position 0.95*4 = 3.8 -> 4 + 0.8*(5-4) = 4.8 ; 40 + 0.8*10 = 48
    np.testing.assert_allclose(percentile_ucb(paths, 95), [4.8, 48.0])
    # 50th: the medians
    np.testing.assert_allclose(percentile_ucb(paths, 50), [3.0, 30.0])
    assert max_ucb(np.array([4.8, 48.0, 7.0])) == 48.0


def test_max_ucb_empty_raises():
    with pytest.raises(ValueError):
        max_ucb(np.array([]))


def test_spectral_radius():
    assert ar_spectral_radius(np.array([0.5])) == pytest.approx(0.5)
    # v_t = 1.75 v_{t-1} - 0.7 v_{t-2}: roots of z^2 - 1.75 z + 0.7
    assert ar_spectral_radius(np.array([1.75, -0.7])) == pytest.approx(
        (1.75 + np.sqrt(1.75**2 - 2.8)) / 2
    )
    assert ar_spectral_radius(np.array([])) == 0.0


def test_fallback_ucb_hand_computed():
    y = np.array([0.0, 1.0, 3.0, 6.0])  # diffs 1,2,3 -> sd 1
    u = fallback_ucb(y, 4, 95.0)
    z = 1.6448536269514722
    np.testing.assert_allclose(u, 6.0 + z * np.sqrt([1, 2, 3, 4]))


def test_names_compose_components():
    f = forecaster_from_name("ar2-arch1")
    assert f == Forecaster(AR(2), ARCH(1)) and f.name == "ar2-arch1"
    assert forecaster_from_name("AR1-const").volatility == ConstantVariance()
    assert forecaster_from_name("ar2-garch11").volatility == GARCH(1, 1)
    for bad in ("ar2-foo", "arima", "ar2-arch0"):
        with pytest.raises(O2OError):
            forecaster_from_name(bad)
    with pytest.raises(O2OError):
        Forecaster(quantile=100)


def _noisy(seed=0, n=25):
    rng = np.random.default_rng(seed)
    return np.r_[np.full(5, 100.0), 100 + rng.normal(0, 10, n)]


@pytest.mark.parametrize(
    "name", ["ar2-arch1", "ar2-const", "ar2-garch11", "ar1-arch1", "ar0-const"]
)
def test_each_model_gives_a_finite_ucb(name):
    y = _noisy()
    fc = forecaster_from_name(name).ucb(y, 6, np.random.default_rng(0))
    assert fc.ucb.shape == (6,) and np.all(np.isfinite(fc.ucb))
    assert fc.max_ucb == fc.ucb.max()


def test_deterministic_under_seed_and_sensitive_to_it():
    y = _noisy(1)
    f = Forecaster()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = f.ucb(y, 8, np.random.default_rng(3))
        b = f.ucb(y, 8, np.random.default_rng(3))
        c = f.ucb(y, 8, np.random.default_rng(4))
    np.testing.assert_array_equal(a.ucb, b.ucb)
    assert a.fallback is None
    assert not np.array_equal(a.ucb, c.ucb)


def test_ucb_is_percentile_of_arch_simulations():
    """The UCB equals the 95th percentile of arch's own simulated paths."""
    from arch.univariate import ARCH as ArchVol
    from arch.univariate import ARX

    y = _noisy(2)
    scale, centre = y.std(), y.mean()
    res = ARX((y - centre) / scale, lags=2, volatility=ArchVol(p=1), rescale=False).fit(disp="off")
    g = np.random.default_rng(7)
    sims = res.forecast(
        horizon=5,
        method="simulation",
        simulations=100,
        reindex=False,
        rng=lambda size: g.standard_normal(size),
    ).simulations.values[-1]
    expected = np.percentile(sims * scale + centre, 95, axis=0)
    got = Forecaster().ucb(y, 5, np.random.default_rng(7))
    np.testing.assert_allclose(got.ucb, expected, rtol=1e-6)


def test_flat_series_falls_back_with_warning():
    y = np.full(6, 42.0)  # the 5 pseudo-observations and a first equal estimate
    with pytest.warns(ForecastFallbackWarning, match="flat"):
        fc = Forecaster().ucb(y, 4, np.random.default_rng(0))
    np.testing.assert_allclose(fc.ucb, 42.0)
    assert fc.fallback == "flat series"


def test_explosive_fit_falls_back():
    y = np.r_[np.full(5, 100.0), 100 * 1.3 ** np.arange(1, 12)]  # geometric growth
    with pytest.warns(ForecastFallbackWarning, match="explosive"):
        fc = Forecaster().ucb(y, 10, np.random.default_rng(0))
    assert np.all(np.isfinite(fc.ucb))
    np.testing.assert_allclose(fc.ucb, fallback_ucb(y, 10, 95.0))
    # with the guard disabled, the explosive paths are simulated as fitted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = Forecaster(max_root=np.inf).ucb(y, 10, np.random.default_rng(0))
    assert raw.fallback is None


def test_non_finite_series_falls_back():
    with pytest.warns(ForecastFallbackWarning):
        fc = Forecaster().ucb(np.array([1.0, np.nan, 2.0]), 2, np.random.default_rng(0))
    np.testing.assert_allclose(fc.ucb, [2.0, 2.0])  # finite part [1, 2]: one diff, sd 0


@pytest.mark.parametrize("n_obs", [1, 2, 3])
def test_shortest_series_never_crash(n_obs):
    y = np.r_[np.full(5, 10.0), np.linspace(11, 20, n_obs)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fc = Forecaster().ucb(y, 3, np.random.default_rng(0))
    assert np.all(np.isfinite(fc.ucb))


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"name": "ar999-garch99"}, r"AR lags must be in \[0, 8\], got 999"),
        ({"name": "ar2-garch99"}, r"garch99: order p must be in \[0, 8\], got 9"),
        ({"name": "ar2-arch12"}, r"arch12: order p must be in \[0, 8\]"),
        ({"simulations": 10**10}, r"simulations must be an integer in \[1, 100000\]"),
        ({"simulations": 1e10}, r"simulations must be an integer"),
        ({"simulations": 100.0}, r"simulations must be an integer"),
        ({"max_root": float("nan")}, r"max_root must be a number > 0"),
        ({"max_root": 0.0}, r"max_root must be a number > 0"),
        ({"max_root": "1"}, r"max_root must be a number > 0"),
        ({"quantile": float("nan")}, r"quantile must be in \(0, 100\)"),
        ({"quantile": True}, r"quantile must be in \(0, 100\)"),
    ],
)
def test_settings_that_would_only_fall_back_are_refused(kwargs, needle):
    """Issue 22.21: ar999-garch99, --simulations 1e10, max_root = nan were accepted and every
    forecast silently fell back."""
    kw = dict(kwargs)
    with pytest.raises(O2OError, match=needle) as e:
        forecaster_from_name(kw.pop("name", "ar2-arch1"), **kw)
    assert "\n" not in str(e.value)


def test_limits_themselves_are_accepted():
    f = forecaster_from_name("ar8-garch88", simulations=100_000, max_root=float("inf"))
    assert f.name == "ar8-garch88" and f.simulations == 100_000


@pytest.mark.parametrize("pseudo, ok", [(10**11, False), (0, False), (2.0, False), (10_000, True)])
def test_pseudo_observations_are_bounded(pseudo, ok):
    """Issue 22.20: --pseudo-obs 1e11 ended in an allocation traceback."""
    from o2o_select.core.forecast_settings import ForecastSettings

    s = ForecastSettings(pseudo_observations=pseudo)
    if ok:
        assert s.ours_config().pseudo_observations == pseudo
    else:
        with pytest.raises(O2OError, match=r"pseudo_observations must be an integer in \[1, 1"):
            s.ours_config()

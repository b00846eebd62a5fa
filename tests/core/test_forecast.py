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
    random_walk_ucb,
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
        fc = Forecaster().ucb(y, 10, np.random.default_rng(0), pseudo=5)
    assert np.all(np.isfinite(fc.ucb))
    # spread from the real observations only (the default); legacy: every difference
    np.testing.assert_allclose(fc.ucb, random_walk_ucb(y[5:], 10, 95.0))
    with pytest.warns(ForecastFallbackWarning, match="explosive"):
        old = Forecaster(unfittable="legacy").ucb(y, 10, np.random.default_rng(0), pseudo=5)
    np.testing.assert_allclose(old.ucb, fallback_ucb(y, 10, 95.0))
    # with the guard disabled, the explosive paths are simulated as fitted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = Forecaster(max_root=np.inf).ucb(y, 10, np.random.default_rng(0))
    assert raw.fallback is None


def test_non_finite_series_falls_back():
    with pytest.warns(ForecastFallbackWarning):
        fc = Forecaster(unfittable="legacy").ucb(
            np.array([1.0, np.nan, 2.0]), 2, np.random.default_rng(0)
        )
    np.testing.assert_allclose(fc.ucb, [2.0, 2.0])  # finite part [1, 2]: one diff, sd 0
    with pytest.warns(ForecastFallbackWarning):
        fc = Forecaster().ucb(np.array([1.0, np.nan, 2.0]), 2, np.random.default_rng(0))
    # the random walk's own estimate from one difference: s = |2 - 1|
    np.testing.assert_allclose(fc.ucb, 2.0 + Z95 * np.sqrt([1.0, 2.0]))


@pytest.mark.parametrize("n_obs", [1, 2, 3])
def test_shortest_series_never_crash(n_obs):
    y = np.r_[np.full(5, 10.0), np.linspace(11, 20, n_obs)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fc = Forecaster().ucb(y, 3, np.random.default_rng(0))
    assert np.all(np.isfinite(fc.ucb))


# -- where the paper's model is unfittable (issue 25) ------------------------------------------
#: Five pseudo-observations of v_B = 76 and a first estimate far below it (the issue's bank).
FIRST = np.r_[np.full(5, 76.0), 7.1]
Z95 = 1.6448536269514722  # Phi^-1(0.95)


def _ucb(mode, y, horizon, pseudo, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ForecastFallbackWarning)
        return Forecaster(unfittable=mode, **kw).ucb(y, horizon, np.random.default_rng(0), pseudo)


@pytest.mark.parametrize("n", [4, 5, 6, 7, 8])
def test_fittable_says_what_arch_refuses(n):
    """``Forecaster.fittable`` is arch's own parameter-count rule, for each rung of the ladder."""
    from arch.univariate import ARX

    y = np.random.default_rng(n).normal(size=n)
    for mean, vol in Forecaster().ladder():
        model = ARX(y, lags=mean.lags, volatility=vol.build(), rescale=False)
        try:
            model.fit(disp="off", show_warning=False)
            refused = False
        except ValueError as e:  # "number of parameters ..." or "Insufficient data ..."
            refused = "parameters" in str(e) or "Insufficient data" in str(e)
        assert refused == (not Forecaster.fittable(mean, vol, n)), (n, mean, vol)


def test_the_paper_model_needs_seven_points():
    f = Forecaster()
    assert [f.fittable(f.mean, f.volatility, n) for n in (6, 7)] == [False, True]
    assert [(m.lags, v.label) for m, v in f.ladder()] == [(2, "arch1"), (2, "const"), (1, "const")]


def test_last_is_the_first_estimate_below_vb():
    fc = _ucb("last", FIRST, 7, 5)
    np.testing.assert_array_equal(fc.ucb, np.full(7, 7.1))
    assert fc.model == "last" and "too few points" in fc.fallback
    assert fc.max_ucb < 76.0  # an untried candidate (pushed at v_B) now comes first


def test_legacy_spreads_the_pseudo_observation_jump():
    """Hand-computed: diffs (0, 0, 0, 0, -68.9), s.d. (ddof 1) sqrt(3797.768 / 4) = 30.813,
    so ucb_1 = 57.8 and the max-UCB over 7 steps, 7.1 + z * 30.813 * sqrt(7) = 141.2, is far
    above v_B = 76."""
    fc = _ucb("legacy", FIRST, 7, 5)
    s = np.std(np.diff(FIRST), ddof=1)
    assert s == pytest.approx(30.8130, abs=1e-4)
    np.testing.assert_allclose(fc.ucb, 7.1 + Z95 * s * np.sqrt(np.arange(1, 8)))
    assert fc.ucb[0] == pytest.approx(57.78, abs=0.01) and fc.max_ucb == pytest.approx(
        141.2, abs=0.1
    )
    assert fc.model == "random-walk" and "number of parameters" in fc.fallback


def test_random_walk_spreads_real_differences_only():
    # no real difference yet: the bound is the estimate itself
    np.testing.assert_array_equal(_ucb("random-walk", FIRST, 3, 5).ucb, np.full(3, 7.1))
    # one pseudo-observation, real 7.1 -> 9.0 -> 8.0: s = sqrt((1.9^2 + 1^2) / 2) = 1.5182
    y = np.array([76.0, 7.1, 9.0, 8.0])
    fc = _ucb("random-walk", y, 3, 1)
    s = np.sqrt((1.9**2 + 1.0**2) / 2)
    assert s == pytest.approx(1.51822, abs=1e-5)
    np.testing.assert_allclose(fc.ucb, 8.0 + Z95 * s * np.sqrt([1.0, 2.0, 3.0]))
    assert fc.model == "random-walk"


@pytest.mark.parametrize("first", [7.1, 7.0, 0.0, 50.0, 120.0])
def test_ladder_ends_at_the_last_estimate_at_the_papers_constants(first):
    """With five equal pseudo-observations every AR(p) regressor is collinear with the
    constant, so no smaller rung is fitted, whatever the first estimate (arch itself raises
    LinAlgError for 7.1 but returns an arbitrary AR(1)-const fit for 7.0)."""
    y = np.r_[np.full(5, 76.0), first]
    fc = _ucb("ladder", y, 4, 5)
    np.testing.assert_array_equal(fc.ucb, np.full(4, first))
    assert fc.model == "last"
    assert "ar2-const: collinear" in fc.fallback and "ar1-const: collinear" in fc.fallback


def test_identified_is_full_column_rank_of_the_regressors():
    flat_lags = np.r_[np.full(5, 76.0), 7.0]  # every AR(1) lag is 76: (1, 76) rows only
    assert not AR(1).identified(flat_lags) and not AR(2).identified(flat_lags)
    assert AR(0).identified(flat_lags)  # the constant alone
    two = np.r_[np.full(5, 76.0), 7.0, 9.0]
    assert AR(1).identified(two)  # lags 76 (x 5) and 7
    # AR(2) rows (1, 76, 76) x 4 and (1, 7, 76): the second lag is 76 throughout, rank 2 < 3
    assert not AR(2).identified(two)
    assert AR(2).identified(np.r_[two, 12.0])  # adds (1, 9, 7): rank 3
    assert not AR(2).identified(np.array([1.0, 2.0, 3.0]))  # 1 usable point, 3 columns


def test_the_papers_model_is_fitted_where_arch_accepts_it_identified_or_not():
    """Seven points (two real estimates): AR(2) is not identified, but line 14 says fit, and
    arch does; only the ladder's smaller rungs are held to identification."""
    y = np.r_[np.full(5, 76.0), 7.0, 9.0]
    assert not Forecaster().mean.identified(y)
    fits = [_ucb(mode, y, 3, 5, standardize=s) for mode in ("last", "ladder") for s in (1, 0)]
    assert all(fc.model == "ar2-arch1" and fc.fallback is None for fc in fits)
    np.testing.assert_array_equal(fits[0].ucb, fits[2].ucb)  # the same fit in both modes
    # AR-ARCH is affine-equivariant, but here the mean is not identified: the standardised
    # and the raw series lead QML to different fits
    assert not np.allclose(fits[0].ucb, fits[1].ucb, rtol=0.05)


#: One pseudo-observation of v_B = 76, then real estimates: the first n points make each rung
#: of the ladder the largest model arch can fit (AR(1)-const: 3 parameters on n - 1 = 4
#: usable points; AR(2)-const: 4 on 4; AR(2)-ARCH(1): 5 on 5).
RUNGS = [76.0, 7.1, 9.0, 12.0, 10.0, 14.0, 13.0]


@pytest.mark.parametrize(
    ("n", "lags", "vol"),
    [(5, 1, ConstantVariance), (6, 2, ConstantVariance), (7, 2, ARCH)],
)
def test_ladder_fits_the_largest_model_arch_can(n, lags, vol):
    """Each rung is arch's own fit of the largest model the points allow (standardised,
    simulated with the same shocks): n = 5 -> AR(1)-const, 6 -> AR(2)-const, 7 -> the
    paper's AR(2)-ARCH(1) itself."""
    from arch.univariate import ARX

    y = np.array(RUNGS[:n])
    fc = _ucb("ladder", y, 5, 1)
    want = f"ar{lags}-{vol().label}"
    assert fc.model == want
    if want == "ar2-arch1":
        assert fc.fallback is None  # the configured model: no fallback at all
    else:
        assert fc.fallback.startswith(f"too few points for ar2-arch1 ({n})")
    c, s = y.mean(), y.std()
    res = ARX((y - c) / s, lags=lags, volatility=vol().build(), rescale=False).fit(disp="off")
    assert res.convergence_flag == 0
    g = np.random.default_rng(0)
    sims = res.forecast(
        horizon=5, method="simulation", simulations=100, reindex=False,
        rng=lambda size: g.standard_normal(size),
    ).simulations.values[-1]  # fmt: skip
    np.testing.assert_allclose(fc.ucb, np.percentile(sims * s + c, 95, axis=0), rtol=1e-6)
    assert fc.max_ucb == pytest.approx(float(np.max(fc.ucb)))
    # the other modes do not fit a smaller model: below seven points they give the estimate
    # (last) or the real-differences random walk
    if n < 7:
        np.testing.assert_array_equal(_ucb("last", y, 5, 1).ucb, np.full(5, y[-1]))
        np.testing.assert_allclose(
            _ucb("random-walk", y, 5, 1).ucb, random_walk_ucb(y[1:], 5, 95.0)
        )


def test_once_fittable_every_mode_uses_the_papers_model():
    y = _noisy(3, n=6)
    ucbs = [_ucb(m, y, 4, 5) for m in ("last", "random-walk", "ladder", "legacy")]
    assert {fc.model for fc in ucbs} == {"ar2-arch1"}
    for fc in ucbs[1:]:
        np.testing.assert_array_equal(fc.ucb, ucbs[0].ucb)


def test_raw_series_fit_is_a_different_finite_forecast():
    y = _noisy(4)
    std, raw = _ucb("last", y, 4, 5), _ucb("last", y, 4, 5, standardize=False)
    assert raw.model in ("ar2-arch1", "random-walk") and np.all(np.isfinite(raw.ucb))
    assert not np.allclose(std.ucb, raw.ucb)


def test_unfittable_mode_and_pseudo_are_checked():
    with pytest.raises(O2OError, match="unfittable must be one of last, random-walk"):
        Forecaster(unfittable="zero")
    with pytest.raises(ValueError, match="pseudo"):
        Forecaster().ucb(FIRST, 3, np.random.default_rng(0), pseudo=6)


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


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"model": "ar1-garch11", "quantile": 90.0, "pseudo_observations": 2, "standardize": False},
    ],
)
def test_forecast_settings_of_an_ours_config_is_the_inverse_of_ours_config(kw):
    from o2o_select.core.forecast_settings import ForecastSettings

    s = ForecastSettings(**kw)
    assert ForecastSettings.of(s.ours_config()) == s


def test_the_default_forecaster_is_forecast_settings_model_and_constants():
    from o2o_select.core.forecast import forecaster_from_name
    from o2o_select.core.forecast_settings import ForecastSettings

    s = ForecastSettings()
    assert Forecaster() == forecaster_from_name(s.model) == s.ours_config().forecaster
    assert Forecaster().name == s.model == "ar2-arch1"

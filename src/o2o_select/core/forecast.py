"""Value-forecast models: a mean model plus a volatility model, fitted with ``arch``.

The paper's model (equations 1--4) is AR(2)-ARCH(1)::

    mu_t      = beta_0 + beta_1 v_{t-1} + beta_2 v_{t-2}        (1)
    v_t       = mu_t + eps_t                                    (2)
    eps_t     = sigma_t eta_t,   eta_t ~ iid N(0, 1)            (3)
    sigma^2_t = alpha_0 + alpha_1 eps^2_{t-1}                   (4)

Composed the way ``arch`` composes it (``ARX(y, lags=2, volatility=ARCH(p=1))``)::

    Forecaster(mean=AR(lags=2), volatility=ARCH(p=1))
    forecaster_from_name("ar2-arch1")          # the same

:meth:`Forecaster.ucb` fits the model, simulates ``R`` future paths with
seeded standard-normal shocks, and returns the per-step ``q``-th percentile
(the UCB, ``bar v_{t'}``) and its maximum over the horizon (the max-UCB,
``bar v_*``).

Fallback.  Short, flat or trending value series break the fit in predictable
ways: a flat series has zero variance; the optimiser may not converge; a
rising series often yields an AR part with a root on or outside the unit
circle, whose simulated paths explode geometrically.  None of these may crash
a run.  When the fit fails, does not converge, is explosive (companion
spectral radius above ``max_root``) or simulation produces non-finite values,
:func:`fallback_ucb` is used instead and a :class:`ForecastFallbackWarning`
is emitted.  The fallback is a driftless Gaussian random walk from the last
observation whose step s.d. is the s.d. of the series' first differences:
``ucb_h = v_last + z_q * s * sqrt(h)``.  It keeps the uncertainty growing with
the horizon (so a candidate is not dropped for lack of a model) but never
extrapolates a trend -- conservative in exactly the way an explosive AR fit is
not.

Unfittable series (what the paper leaves open).  ``arch`` estimates a model
only when it has at least as many usable observations as parameters: AR(p)
uses ``n - p`` of ``n`` points and has ``1 + p`` mean and the volatility's
parameters, so AR(2)-ARCH(1) (5 parameters) needs ``n >= 7``.  Algorithm 1
opens each series with ``t̲ = 5`` pseudo-observations of ``v_B``, so after a
candidate's first evaluation its series has 6 points and the paper's model
cannot be fitted at all; the paper does not say what happens then.
:attr:`Forecaster.unfittable` declares it (:data:`UNFITTABLE_MODES`):

* ``"last"`` (the default): the UCB is the last estimate, flat over the
  horizon.  With no real difference observed there is no estimate of the
  candidate's own variability, and the pseudo-observations are a flat prior
  (``v_B`` with no spread); so a first estimate below ``v_B`` ranks below every
  untried candidate -- the paper's "if a selected policy is not improving,
  other candidate policies are selected" -- and one above it keeps the pick.
* ``"random-walk"``: the driftless random walk ``v_last + z_q s sqrt(h)``
  with ``s`` estimated from real observations only,
  ``s = sqrt(mean(d_k^2))`` over the differences ``d_k`` between consecutive
  *real* estimates (the random walk's maximum-likelihood step s.d., defined
  from one difference on); with no real difference yet, ``s = 0`` and the
  bound is the last estimate.  The jump from the pseudo-observations to the
  first estimate is never a step of the series.
* ``"ladder"``: the largest model of the configured family that ``arch`` can
  fit with the points there are, tried in the order AR(p)-volatility, then
  AR(p)-const, ..., AR(1)-const (for the paper: AR(2)-ARCH(1), AR(2)-const,
  AR(1)-const); a rung whose mean is not identified (collinear regressors,
  :meth:`AR.identified`) or whose fit fails (or does not converge, or is
  explosive) gives way to the next, and the last estimate is the UCB if none
  fits.  With ``t̲ = 5`` and one real estimate every usable observation of an
  AR(p) has the same lagged values (all ``v_B``), so the regressors are
  collinear for every ``p >= 1`` and the ladder ends at the last estimate: at
  the paper's constants it decides as ``"last"`` does.  (The check is made
  before ``arch`` is called: on such a design ``arch`` raises
  ``LinAlgError`` for some first estimates and returns an arbitrary fit for
  others -- 153 of 201 first estimates 0, 1, ..., 200 against ``v_B = 76``.
  A constant-mean rung is left out on purpose: its spread would again come
  from the jump off the pseudo-observations.)

The configured model itself is fitted wherever ``arch`` accepts it (line 14
of Algorithm 1 taken literally), identified or not.  With ``t̲ = 5`` its
AR(2) mean is *not* identified at a candidate's second estimate either (7
points: the second lag of every usable observation is ``v_B``, collinear
with the constant), so there ``arch``'s QML returns one of a line of
equally good mean fits -- the one its least-squares starting values lead to,
which depends on how the series is scaled (``standardize``).  From the third
estimate on (8 points) the model is identified.
* ``"legacy"``: the behaviour before this setting existed -- the fit is tried,
  ``arch`` refuses it, and the random-walk fallback takes its spread from all
  first differences, the pseudo-observation jump included, so a first
  estimate far below ``v_B`` gets a *larger* UCB than ``v_B``.

Outside ``"legacy"``, every random-walk fallback (failed, non-converged or
explosive fits) takes its spread from real observations only, as above.
Every :class:`UCBForecast` says which model produced it (``model``): the
configured model's name, a smaller model of the ladder, ``"last"`` or
``"random-walk"``.

References
----------
.. [1] A. K. Bozkurt, X. Xu, S. Zhang, M. Pajic and Y. Motai, "Adaptive Policy
   Selection and Fine-Tuning under Interaction Budgets for Offline-to-Online
   Reinforcement Learning", L4DC 2026 (``../shared/paper.tex``), Section 3,
   equations 1--4 and Algorithm 1, lines 14--18 (fit, simulate, UCB, max-UCB).
.. [2] R. F. Engle, "Autoregressive conditional heteroscedasticity with estimates of
   the variance of United Kingdom inflation", Econometrica 50(4), 987--1007, 1982.
.. [3] T. Bollerslev, "Generalized autoregressive conditional heteroskedasticity",
   Journal of Econometrics 31(3), 307--327, 1986.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import asdict, dataclass, field
from statistics import NormalDist
from typing import Any

import numpy as np

from o2o_select.core.checks import is_int
from o2o_select.core.errors import ForecastFallbackWarning, O2OError
from o2o_select.core.forecast_settings import ForecastSettings

#: Largest AR lag and ARCH/GARCH order a model name may ask for: a budget's
#: series has a few dozen points, so higher orders cannot be fitted and would
#: only ever fall back (``ar999-garch99`` silently did).
MAX_ORDER = 8
#: Most simulated paths per forecast (paper: 100); beyond it the simulation
#: cannot be allocated (``--simulations 1e10`` silently fell back).
MAX_SIMULATIONS = 100_000

# --------------------------------------------------------------------------
# pure math
# --------------------------------------------------------------------------


def percentile_ucb(paths: np.ndarray, q: float) -> np.ndarray:
    """Per-step UCB: the ``q``-th percentile (0-100) across simulated paths.

    ``paths`` has shape ``(R, H)``; the result has shape ``(H,)``.  Uses
    numpy's default (linear-interpolation) percentile definition.
    """
    paths = np.asarray(paths, dtype=float)
    if paths.ndim != 2 or paths.shape[0] == 0:
        raise ValueError(f"paths must be a non-empty (R, H) array, got shape {paths.shape}")
    return np.percentile(paths, q, axis=0)


def max_ucb(ucb: np.ndarray) -> float:
    """``bar v_* = max_{t'} bar v_{t'}`` over the forecast horizon."""
    ucb = np.asarray(ucb, dtype=float)
    if ucb.size == 0:
        raise ValueError("max-UCB of an empty horizon is undefined")
    return float(np.max(ucb))


def ar_spectral_radius(coefs: np.ndarray) -> float:
    """Largest modulus of the AR companion matrix's eigenvalues.

    Below 1: stationary; 1 or above: unit root or explosive.  ``coefs`` are
    ``beta_1..beta_p``.
    """
    coefs = np.asarray(coefs, dtype=float)
    p = coefs.size
    if p == 0:
        return 0.0
    companion = np.zeros((p, p))
    companion[0, :] = coefs
    if p > 1:
        companion[1:, :-1] = np.eye(p - 1)
    return float(np.max(np.abs(np.linalg.eigvals(companion))))


def fallback_ucb(series: np.ndarray, horizon: int, q: float) -> np.ndarray:
    """The documented fallback bound (see module docstring).

    ``ucb_h = v_last + z_q * s * sqrt(h)`` for ``h = 1..horizon`` where ``s`` is
    the sample s.d. (ddof=1) of the first differences, 0 for fewer than two
    differences.
    """
    series = np.asarray(series, dtype=float)
    diffs = np.diff(series)
    s = float(np.std(diffs, ddof=1)) if diffs.size >= 2 else 0.0
    z = NormalDist().inv_cdf(q / 100.0)
    h = np.arange(1, horizon + 1, dtype=float)
    return series[-1] + z * s * np.sqrt(h)


def random_walk_ucb(real: np.ndarray, horizon: int, q: float) -> np.ndarray:
    """The random-walk bound with its spread from real observations only.

    ``ucb_h = v_last + z_q * s * sqrt(h)`` with ``s = sqrt(mean(d_k^2))`` over
    the first differences ``d_k`` of ``real`` (the driftless random walk's
    maximum-likelihood step s.d.), 0 when ``real`` has fewer than two points;
    ``real`` holds the candidate's estimates without the pseudo-observations.
    """
    real = np.asarray(real, dtype=float)
    if real.size == 0:
        raise ValueError("the random-walk bound needs at least one real observation")
    diffs = np.diff(real)
    s = float(np.sqrt(np.mean(diffs**2))) if diffs.size >= 1 else 0.0
    z = NormalDist().inv_cdf(q / 100.0)
    h = np.arange(1, horizon + 1, dtype=float)
    return real[-1] + z * s * np.sqrt(h)


#: What :class:`Forecaster` does where its model cannot be fitted (see the module docstring).
UNFITTABLE_MODES = ("last", "random-walk", "ladder", "legacy")


# --------------------------------------------------------------------------
# model components
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class AR:
    """AR(p) mean with a constant: ``mu_t = beta_0 + sum_k beta_k v_{t-k}`` (eq. 1)."""

    lags: int = 2

    def build(self, y: np.ndarray, volatility: Any) -> Any:
        """The ``arch`` mean model of ``y`` (eqs. 1--2) with ``volatility``'s shocks."""
        from arch.univariate import ARX, ConstantMean

        if self.lags == 0:
            return ConstantMean(y, volatility=volatility, rescale=False)
        return ARX(y, lags=self.lags, constant=True, volatility=volatility, rescale=False)

    @property
    def label(self) -> str:
        """Name part of the mean model, ``ar<p>``."""
        return f"ar{self.lags}"

    def identified(self, y: np.ndarray) -> bool:
        """Whether ``y`` identifies the mean: its regressors have full column rank.

        The regressors of the ``n - p`` usable observations are ``(1, v_{t-1}, ...,
        v_{t-p})``; where they are collinear (e.g. every lag a pseudo-observation
        ``v_B``) the least-squares problem has no unique solution, and whatever
        ``arch`` returns there (it raises ``LinAlgError`` for some values and
        returns a fit for others) depends on rounding, not on the data.  The rank
        is taken on the standardised series (affine maps keep it) with numpy's
        default tolerance.
        """
        y = np.asarray(y, dtype=float)
        n, p = y.size, self.lags
        if n - p < 1 + p:
            return False
        sd = float(np.std(y))
        z = (y - float(np.mean(y))) / (sd if sd > 0 else 1.0)
        x = np.column_stack([np.ones(n - p), *(z[p - k : n - k] for k in range(1, p + 1))])
        return int(np.linalg.matrix_rank(x)) == 1 + p


@dataclass(frozen=True)
class ConstantVariance:
    """Homoscedastic shocks: ``sigma^2_t = alpha_0``."""

    def build(self) -> Any:
        """The ``arch`` constant-variance process."""
        from arch.univariate import ConstantVariance as _CV

        return _CV()

    @property
    def label(self) -> str:
        """Name part of the volatility model, ``const``."""
        return "const"

    @property
    def n_params(self) -> int:
        """Number of volatility parameters (``alpha_0``)."""
        return 1


@dataclass(frozen=True)
class ARCH:
    """ARCH(p): ``sigma^2_t = alpha_0 + sum_k alpha_k eps^2_{t-k}`` (eq. 4 for p=1)."""

    p: int = 1

    def build(self) -> Any:
        """The ``arch`` ARCH(p) process (eq. 4 for p=1)."""
        from arch.univariate import ARCH as _ARCH

        return _ARCH(p=self.p)

    @property
    def label(self) -> str:
        """Name part of the volatility model, ``arch<p>``."""
        return f"arch{self.p}"

    @property
    def n_params(self) -> int:
        """Number of volatility parameters (``alpha_0`` and ``p`` ARCH terms)."""
        return 1 + self.p


@dataclass(frozen=True)
class GARCH:
    """GARCH(p, q): ARCH terms plus lagged conditional variances."""

    p: int = 1
    q: int = 1

    def build(self) -> Any:
        """The ``arch`` GARCH(p, q) process."""
        from arch.univariate import GARCH as _GARCH

        return _GARCH(p=self.p, q=self.q)

    @property
    def label(self) -> str:
        """Name part of the volatility model, ``garch<p><q>``."""
        return f"garch{self.p}{self.q}"

    @property
    def n_params(self) -> int:
        """Number of volatility parameters (``alpha_0``, ``p`` ARCH and ``q`` GARCH terms)."""
        return 1 + self.p + self.q


Volatility = ConstantVariance | ARCH | GARCH


@dataclass(frozen=True)
class UCBForecast:
    """A forecast's UCB per future step and its maximum.

    ``fallback`` names why the configured model did not produce the UCB
    (``None`` if it did); ``model`` names what did: a model's name such as
    ``ar2-arch1`` or ``ar2-const`` (a smaller model of the ladder),
    ``"last"`` or ``"random-walk"`` (``""``: not said, e.g. a scripted forecast).
    """

    ucb: np.ndarray
    max_ucb: float
    fallback: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    model: str = ""


def _is_real(x: Any) -> bool:
    """A real number (int or float, numpy's too), not a bool; NaN and inf included."""
    real = int | float | np.integer | np.floating
    return not isinstance(x, bool | np.bool_) and isinstance(x, real)


@dataclass(frozen=True)
class Forecaster:
    """Mean model + volatility model, fitted by QML with ``arch``; UCB by simulation.

    Parameters
    ----------
    mean, volatility
        Model components (default: the paper's AR(2)-ARCH(1), read from
        ``ForecastSettings.model``).
    simulations
        ``R``, the number of simulated paths (paper: 100).
    quantile
        The UCB percentile in ``(0, 100)`` (paper: 95).
    max_root
        An AR fit whose companion spectral radius exceeds this is treated as
        explosive and replaced by the fallback.  ``inf`` disables the check.
    unfittable
        What gives the UCB where the series has too few points for the model:
        one of :data:`UNFITTABLE_MODES` (module docstring).
    standardize
        Fit to ``(y - mean(y)) / sd(y)`` and map the paths back (AR-ARCH is
        affine-equivariant; ``arch``'s optimiser is best conditioned near unit
        scale), or fit the raw series.
    """

    mean: AR = field(default_factory=lambda: model_parts(ForecastSettings.model)[0])
    volatility: Volatility = field(default_factory=lambda: model_parts(ForecastSettings.model)[1])
    simulations: int = ForecastSettings.simulations
    quantile: float = ForecastSettings.quantile
    max_root: float = ForecastSettings.max_root
    unfittable: str = ForecastSettings.unfittable
    standardize: bool = ForecastSettings.standardize

    def __post_init__(self) -> None:
        if not is_int(self.simulations, 1, numpy_ints=True) or self.simulations > MAX_SIMULATIONS:
            raise O2OError(
                f"simulations must be an integer in [1, {MAX_SIMULATIONS}], "
                f"got {self.simulations!r}"
            )
        if not _is_real(self.quantile) or not 0.0 < self.quantile < 100.0:
            raise O2OError(f"quantile must be in (0, 100), got {self.quantile!r}")
        if not _is_real(self.max_root) or not self.max_root > 0:  # NaN fails too; inf is allowed
            raise O2OError(f"max_root must be a number > 0 (inf: no check), got {self.max_root!r}")
        if not is_int(self.mean.lags, 0, numpy_ints=True) or self.mean.lags > MAX_ORDER:
            raise O2OError(f"AR lags must be in [0, {MAX_ORDER}], got {self.mean.lags!r}")
        for order in ("p", "q"):
            v = getattr(self.volatility, order, 0)
            if not is_int(v, 0, numpy_ints=True) or v > MAX_ORDER:
                raise O2OError(
                    f"{self.volatility.label}: order {order} must be in [0, {MAX_ORDER}], got {v!r}"
                )
        if self.unfittable not in UNFITTABLE_MODES:
            raise O2OError(
                f"unfittable must be one of {', '.join(UNFITTABLE_MODES)}, got {self.unfittable!r}"
            )

    @property
    def name(self) -> str:
        """The model's name, e.g. ``ar2-arch1``."""
        return f"{self.mean.label}-{self.volatility.label}"

    def to_dict(self) -> dict[str, Any]:
        """The settings as a plain dict, with the model's ``name``."""
        d = asdict(self)
        d["name"] = self.name
        return d

    def ladder(self) -> list[tuple[AR, Volatility]]:
        """The models tried where the configured one is unfittable, largest first.

        AR(p)-volatility (the configured model), then AR(p)-const down to
        AR(1)-const; for the paper's model: AR(2)-ARCH(1), AR(2)-const, AR(1)-const.
        """
        rungs: list[tuple[AR, Volatility]] = [(self.mean, self.volatility)]
        for lags in range(self.mean.lags, 0, -1):
            rung = (AR(lags), ConstantVariance())
            if rung not in rungs:
                rungs.append(rung)
        return rungs

    @staticmethod
    def fittable(mean: AR, volatility: Volatility, n: int) -> bool:
        """Whether ``arch`` fits ``mean`` with ``volatility`` to ``n`` points.

        ``arch`` refuses more parameters (``1 + p`` mean, the volatility's) than
        the ``n - p`` observations an AR(p) uses.
        """
        return 1 + mean.lags + volatility.n_params <= n - mean.lags

    def ucb(
        self, series: np.ndarray, horizon: int, rng: np.random.Generator, pseudo: int = 0
    ) -> UCBForecast:
        """Fit to ``series`` and return the UCB over the next ``horizon`` steps.

        ``pseudo`` is the number of leading pseudo-observations in ``series``
        (Algorithm 1's ``t̲``): outside ``unfittable="legacy"`` no spread is
        estimated from them.  Where the model has too few points, the UCB is
        what :attr:`unfittable` says.  Never raises for numerical reasons:
        falls back (with a :class:`ForecastFallbackWarning`) as documented in
        the module.
        """
        y = np.asarray(series, dtype=float)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if not 0 <= pseudo < max(y.size, 1):
            raise ValueError(f"pseudo must be in [0, {y.size}), got {pseudo}")
        if self.unfittable == "legacy":
            pseudo = 0  # the old bound: spread from every difference
        if not np.all(np.isfinite(y)):
            keep = np.isfinite(y)
            finite = y[keep]
            if finite.size == 0:
                raise ValueError("cannot forecast a series with no finite value")
            pseudo = int(np.sum(keep[:pseudo]))
            if finite.size == pseudo:
                return self._bound(finite, horizon, "no finite real value", 0, "last")
            return self._bound(finite, horizon, "non-finite values in the series", pseudo)
        scale = float(np.std(y))
        if scale <= 1e-12 * max(1.0, float(np.max(np.abs(y)))):
            return self._bound(y, horizon, "flat series", pseudo)
        if self.unfittable == "legacy":
            return self._fit(y, horizon, rng, self.mean, self.volatility, pseudo)
        if self.fittable(self.mean, self.volatility, y.size):
            return self._fit(y, horizon, rng, self.mean, self.volatility, pseudo)
        why = f"too few points for {self.name} ({y.size})"
        if self.unfittable == "ladder":
            for mean, vol in self.ladder()[1:]:  # [0] is the configured model, refused above
                if not self.fittable(mean, vol, y.size):
                    continue
                if not mean.identified(y):
                    why = f"{why}; {mean.label}-{vol.label}: collinear AR regressors"
                    continue
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ForecastFallbackWarning)
                    fc = self._fit(y, horizon, rng, mean, vol, pseudo)
                if fc.fallback is None:
                    _warn(f"{self.name} forecast used {fc.model}: {why}")
                    return UCBForecast(fc.ucb, fc.max_ucb, why, fc.params, fc.model)
                why = f"{why}; {mean.label}-{vol.label}: {fc.fallback}"  # a rung arch cannot fit
            return self._bound(y, horizon, why, pseudo, "last")
        return self._bound(y, horizon, why, pseudo, self.unfittable)

    def _fit(
        self,
        y: np.ndarray,
        horizon: int,
        rng: np.random.Generator,
        mean: AR,
        vol: Volatility,
        pseudo: int,
    ) -> UCBForecast:
        """Fit ``mean`` with ``vol`` by QML with ``arch``, simulate, take the percentile UCB."""
        label = f"{mean.label}-{vol.label}"
        if self.standardize:
            centre, scale = float(np.mean(y)), float(np.std(y))
        else:
            centre, scale = 0.0, 1.0
        z = (y - centre) / scale
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                model = mean.build(z, vol.build())
                res = model.fit(disp="off", show_warning=False)
            if res.convergence_flag != 0:
                return self._bound(
                    y, horizon, f"fit did not converge (flag {res.convergence_flag})", pseudo
                )
            params = res.params
            coefs = np.array([params.iloc[1 + k] for k in range(mean.lags)])
            radius = ar_spectral_radius(coefs)
            if radius > self.max_root:
                return self._bound(
                    y, horizon, f"explosive AR fit (spectral radius {radius:.3f})", pseudo
                )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fc = res.forecast(
                    horizon=horizon,
                    method="simulation",
                    simulations=self.simulations,
                    reindex=False,
                    rng=lambda size: rng.standard_normal(size),
                )
            paths = np.asarray(fc.simulations.values)[-1] * scale + centre  # (R, H)
        except (ValueError, np.linalg.LinAlgError, ZeroDivisionError, RuntimeError) as e:
            return self._bound(y, horizon, f"fit failed: {type(e).__name__}: {e}", pseudo)
        del caught
        if not np.all(np.isfinite(paths)):
            return self._bound(y, horizon, "non-finite simulated values", pseudo)
        u = percentile_ucb(paths, self.quantile)
        return UCBForecast(u, max_ucb(u), None, {k: float(v) for k, v in params.items()}, label)

    def _bound(
        self, y: np.ndarray, horizon: int, why: str, pseudo: int, kind: str = "random-walk"
    ) -> UCBForecast:
        """A model-free bound (``kind``: ``"random-walk"`` or ``"last"``), with a warning."""
        if kind == "last":
            _warn(f"{self.name} forecast used the last estimate: {why}")
            u = np.full(horizon, float(y[-1]))
        elif self.unfittable == "legacy":
            _warn(f"{self.name} forecast fell back to the random-walk bound: {why}")
            u = fallback_ucb(y, horizon, self.quantile)
        else:
            _warn(f"{self.name} forecast fell back to the random-walk bound: {why}")
            u = random_walk_ucb(y[pseudo:], horizon, self.quantile)
        return UCBForecast(u, max_ucb(u), why, {}, kind)


def _warn(message: str) -> None:
    warnings.warn(message, ForecastFallbackWarning, stacklevel=4)


_NAME = re.compile(r"^ar(?P<lags>\d+)-(?P<vol>const|arch(?P<p>\d+)|garch(?P<gp>\d)(?P<gq>\d))$")

#: Names accepted by :func:`forecaster_from_name` (examples; lags/orders vary).
FORECASTER_EXAMPLES = ("ar2-arch1", "ar2-const", "ar2-garch11", "ar1-arch1", "ar0-const")


def forecaster_from_name(name: str, **kwargs: Any) -> Forecaster:
    """Build a :class:`Forecaster` from a name like ``ar2-arch1``.

    Grammar: ``ar<p>-const`` | ``ar<p>-arch<q>`` | ``ar<p>-garch<p'><q'>``.
    Keyword arguments (``simulations``, ``quantile``, ``max_root``, ``unfittable``,
    ``standardize``) are passed on.
    """
    mean, vol = model_parts(name)
    return Forecaster(mean=mean, volatility=vol, **kwargs)


def model_parts(name: str) -> tuple[AR, Volatility]:
    """The mean and volatility models a name like ``ar2-arch1`` names.

    Raises
    ------
    O2OError
        A name outside the grammar of :func:`forecaster_from_name`, or an order below 1.
    """
    m = _NAME.match(name.strip().lower())
    if m is None:
        raise O2OError(
            f"unknown forecast model {name!r}; expected e.g. {', '.join(FORECASTER_EXAMPLES)}"
        )
    vol: Volatility
    if m["vol"] == "const":
        vol = ConstantVariance()
    elif m["p"] is not None:
        vol = ARCH(p=int(m["p"]))
        if vol.p < 1:
            raise O2OError(f"forecast model {name!r}: ARCH order must be >= 1")
    else:
        vol = GARCH(p=int(m["gp"]), q=int(m["gq"]))
        if vol.p < 1:
            raise O2OError(f"forecast model {name!r}: GARCH p must be >= 1")
    return AR(lags=int(m["lags"])), vol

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

    ``fallback`` names why the fallback bound was used (``None`` if the model was).
    """

    ucb: np.ndarray
    max_ucb: float
    fallback: str | None = None
    params: dict[str, float] = field(default_factory=dict)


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
        Model components (default: the paper's AR(2)-ARCH(1)).
    simulations
        ``R``, the number of simulated paths (paper: 100).
    quantile
        The UCB percentile in ``(0, 100)`` (paper: 95).
    max_root
        An AR fit whose companion spectral radius exceeds this is treated as
        explosive and replaced by the fallback.  ``inf`` disables the check.
    """

    mean: AR = field(default_factory=AR)
    volatility: Volatility = field(default_factory=ARCH)
    simulations: int = ForecastSettings.simulations
    quantile: float = ForecastSettings.quantile
    max_root: float = ForecastSettings.max_root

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

    @property
    def name(self) -> str:
        """The model's name, e.g. ``ar2-arch1``."""
        return f"{self.mean.label}-{self.volatility.label}"

    def to_dict(self) -> dict[str, Any]:
        """The settings as a plain dict, with the model's ``name``."""
        d = asdict(self)
        d["name"] = self.name
        return d

    def ucb(self, series: np.ndarray, horizon: int, rng: np.random.Generator) -> UCBForecast:
        """Fit to ``series`` and return the UCB over the next ``horizon`` steps.

        Never raises for numerical reasons: falls back (with a
        :class:`ForecastFallbackWarning`) as documented in the module.
        """
        y = np.asarray(series, dtype=float)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if not np.all(np.isfinite(y)):
            finite = y[np.isfinite(y)]
            if finite.size == 0:
                raise ValueError("cannot forecast a series with no finite value")
            return self._fallback(finite, horizon, "non-finite values in the series")
        scale = float(np.std(y))
        if scale <= 1e-12 * max(1.0, float(np.max(np.abs(y)))):
            return self._fallback(y, horizon, "flat series")
        # Standardise: AR-ARCH is affine-equivariant, and arch's optimiser is
        # well-conditioned only near unit scale (else DataScaleWarning).
        centre = float(np.mean(y))
        z = (y - centre) / scale
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                model = self.mean.build(z, self.volatility.build())
                res = model.fit(disp="off", show_warning=False)
            if res.convergence_flag != 0:
                return self._fallback(
                    y, horizon, f"fit did not converge (flag {res.convergence_flag})"
                )
            params = res.params
            coefs = np.array([params.iloc[1 + k] for k in range(self.mean.lags)])
            radius = ar_spectral_radius(coefs)
            if radius > self.max_root:
                return self._fallback(
                    y, horizon, f"explosive AR fit (spectral radius {radius:.3f})"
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
            return self._fallback(y, horizon, f"fit failed: {type(e).__name__}: {e}")
        del caught
        if not np.all(np.isfinite(paths)):
            return self._fallback(y, horizon, "non-finite simulated values")
        u = percentile_ucb(paths, self.quantile)
        return UCBForecast(u, max_ucb(u), None, {k: float(v) for k, v in params.items()})

    def _fallback(self, y: np.ndarray, horizon: int, why: str) -> UCBForecast:
        warnings.warn(
            f"{self.name} forecast fell back to the random-walk bound: {why}",
            ForecastFallbackWarning,
            stacklevel=3,
        )
        u = fallback_ucb(y, horizon, self.quantile)
        return UCBForecast(u, max_ucb(u), why, {})


_NAME = re.compile(r"^ar(?P<lags>\d+)-(?P<vol>const|arch(?P<p>\d+)|garch(?P<gp>\d)(?P<gq>\d))$")

#: Names accepted by :func:`forecaster_from_name` (examples; lags/orders vary).
FORECASTER_EXAMPLES = ("ar2-arch1", "ar2-const", "ar2-garch11", "ar1-arch1", "ar0-const")


def forecaster_from_name(name: str, **kwargs: Any) -> Forecaster:
    """Build a :class:`Forecaster` from a name like ``ar2-arch1``.

    Grammar: ``ar<p>-const`` | ``ar<p>-arch<q>`` | ``ar<p>-garch<p'><q'>``.
    Keyword arguments (``simulations``, ``quantile``, ``max_root``) are passed on.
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
    return Forecaster(mean=AR(lags=int(m["lags"])), volatility=vol, **kwargs)

"""Algorithm 1's forecast constants as one named config table.

The paper's values live here once: :class:`~o2o_select.core.forecast.Forecaster`,
:class:`~o2o_select.core.strategies.OursConfig`, the run config (its nested
``[online.forecast]`` table is a :class:`ForecastSettings`) and every command's
options take their defaults from :class:`ForecastSettings`; :data:`PAPER_KEYS`
says which of those defaults are the paper's own values.  Kept
free of imports (no ``arch``, no numpy) so the command line can read the
defaults without paying for the models.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Most pseudo-observations of ``v_B`` a series may start with (paper: 5); more
#: would only allocate (``--pseudo-obs 1e11`` exhausted memory).
MAX_PSEUDO_OBSERVATIONS = 10_000

#: The :class:`ForecastSettings` fields whose defaults are the paper's values
#: (Section 4: ``t̲ = 5``, AR(2)-ARCH(1), ``R = 100``, the 95th percentile); the
#: others are this implementation's choices where the paper leaves it open.
PAPER_KEYS: tuple[str, ...] = ("pseudo_observations", "model", "simulations", "quantile")
#: The fields a :class:`~o2o_select.core.forecast.Forecaster` holds under the same names.
FORECASTER_KEYS: tuple[str, ...] = (
    "simulations",
    "quantile",
    "max_root",
    "unfittable",
    "standardize",
)


@dataclass(frozen=True)
class ForecastSettings:
    """What a config file or command line sets of Algorithm 1's forecasts.

    Parameters
    ----------
    pseudo_observations
        ``t̲``, copies of ``v_B`` that open each candidate's value series (paper: 5).
    model
        Mean model and volatility model by name (paper: ``ar2-arch1``, an
        AR(2) mean with ARCH(1) errors).
    simulations
        ``R``, simulated paths per forecast (paper: 100).
    quantile
        The UCB percentile (paper: 95).
    max_root
        AR companion spectral radius above which the documented fallback bound
        is used (``inf``: never).
    unfittable
        What gives the UCB while a series has too few points for ``model``
        (the paper leaves it open: AR(2)-ARCH(1) needs 7 points, a series has
        6 after its first evaluation).  ``last`` (default): the last estimate,
        so a candidate whose first estimate falls below ``v_B`` gives way to
        the untried ones, as the paper describes; ``random-walk``: a random
        walk whose spread comes from real observations only; ``ladder``: the
        largest model of the family ``arch`` can fit; ``legacy``: the random
        walk with the pseudo-observation jump in its spread (the behaviour
        before this setting).  See :mod:`o2o_select.core.forecast`.
    standardize
        Fit the standardised series (``true``) or the raw one.
    """

    pseudo_observations: int = 5
    model: str = "ar2-arch1"
    simulations: int = 100
    quantile: float = 95.0
    max_root: float = 1.0
    unfittable: str = "last"
    standardize: bool = True

    @classmethod
    def of(cls, ours: Any) -> ForecastSettings:
        """The settings an :class:`~o2o_select.core.strategies.OursConfig` holds.

        The inverse of :meth:`ours_config`: ``ForecastSettings.of(s.ours_config()) == s``.
        """
        f = ours.forecaster
        same = {k: getattr(f, k) for k in FORECASTER_KEYS}
        return cls(pseudo_observations=ours.pseudo_observations, model=f.name, **same)

    def ours_config(self) -> Any:
        """The :class:`~o2o_select.core.strategies.OursConfig` these settings describe.

        Raises
        ------
        O2OError
            An unknown model name or a value out of range, naming it.
        """
        from o2o_select.core.checks import is_int
        from o2o_select.core.errors import O2OError
        from o2o_select.core.forecast import forecaster_from_name
        from o2o_select.core.strategies.ours import OursConfig

        p = self.pseudo_observations
        if not is_int(p, 1, numpy_ints=True) or p > MAX_PSEUDO_OBSERVATIONS:
            raise O2OError(
                f"pseudo_observations must be an integer in [1, {MAX_PSEUDO_OBSERVATIONS}], "
                f"got {p!r}"
            )
        if not isinstance(self.model, str):
            raise O2OError(f"model must be a name like 'ar2-arch1', got {self.model!r}")

        f = forecaster_from_name(self.model, **{k: getattr(self, k) for k in FORECASTER_KEYS})
        return OursConfig(pseudo_observations=self.pseudo_observations, forecaster=f)

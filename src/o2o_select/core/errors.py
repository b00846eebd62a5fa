"""Exceptions and warnings of the decision core.

User-facing problems raise :class:`O2OError` (or a subclass); the CLI prints
its message on one line and exits non-zero.  Never ``assert`` on user input:
asserts vanish under ``python -O``.
"""

from __future__ import annotations


class O2OError(Exception):
    """A problem with user input or configuration; the message names the culprit."""


class ConfigError(O2OError, ValueError):
    """A configuration key or value (a config file's, an option's, an argument's) is unusable.

    A :class:`ValueError` too, so code that guards a call with ``except ValueError``
    (the standard library's convention for bad values) still catches it.
    """


class BankError(O2OError):
    """A curve bank breaks a rule of the ``o2o-curve-bank/1`` format."""


class BudgetError(O2OError):
    """A budget is unusable (too small for one iteration, too large for a bank, ...)."""


class BudgetExceededError(BudgetError):
    """A charge would take the ledger past its hard limit; nothing was run."""


class OracleUnavailableError(O2OError):
    """A strategy asked for true values where none exist (live candidates)."""


class ForecastWarning(UserWarning):
    """Base class of the forecast models' warnings."""


class ForecastFallbackWarning(ForecastWarning):
    """A forecast model could not be used and the documented fallback bound was.

    Raised (as a warning) when the fit fails, does not converge, the series is
    flat, the fitted AR part is explosive, or simulation produced non-finite
    values.  See :func:`o2o_select.core.forecast.fallback_ucb`.
    """


class OPEConfidenceWarning(UserWarning):
    """An OPE ranking is not trustworthy enough to act on its top pick blindly.

    See :func:`o2o_select.core.ope.ranking_confidence` for what is checked.
    """


class DataWarning(UserWarning):
    """A dataset is usable but suspicious (actions outside the env's bounds, ...)."""


class DatasetQualityError(O2OError):
    """A dataset would not be what its kind says (a ``medium`` outside its declared range)."""


class BehaviorPolicyWarning(UserWarning):
    """The behaviour SAC that makes a dataset never beat the random policy."""


class ReplayCacheWarning(UserWarning):
    """Saved replays were changed since they were written (or have no sha256): replayed again."""

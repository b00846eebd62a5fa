"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by leave-one-environment-out cross-validation on the real curve banks
(``benchmarks/strategy_cv.py``; results in ``benchmarks/results/strategy-cv/``):
the settings below are the ones that cross-validation picks when fitted on
every bank.  Replace them here, with the evidence, when a better one wins.
"""

from __future__ import annotations

from o2o_select.core.strategies.adaptive import HalvingConfig

#: Registry name of the recommended strategy.
RECOMMENDED = "halving"
#: Its settings.
RECOMMENDED_CONFIG = HalvingConfig()

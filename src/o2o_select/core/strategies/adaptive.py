"""Where etc, cover, halving and rucbe lived before each got its own module (kept for imports).

The shared frame is :mod:`~o2o_select.core.strategies.tracked`; the strategies are
:mod:`~o2o_select.core.strategies.etc`, :mod:`~o2o_select.core.strategies.cover`,
:mod:`~o2o_select.core.strategies.halving` and :mod:`~o2o_select.core.strategies.rucbe`.
"""

from __future__ import annotations

from o2o_select.core.strategies.cover import CoverConfig, CoverThenCommit
from o2o_select.core.strategies.etc import ETCConfig, ExploreThenCommit
from o2o_select.core.strategies.halving import HalvingConfig, SuccessiveHalving
from o2o_select.core.strategies.rucbe import RUCBE, RUCBEConfig, rucbe_index
from o2o_select.core.strategies.tracked import MONITORS, Tracked, lower_bound, recent_mean

__all__ = [
    "MONITORS",
    "RUCBE",
    "CoverConfig",
    "CoverThenCommit",
    "ETCConfig",
    "ExploreThenCommit",
    "HalvingConfig",
    "RUCBEConfig",
    "SuccessiveHalving",
    "Tracked",
    "lower_bound",
    "recent_mean",
    "rucbe_index",
]

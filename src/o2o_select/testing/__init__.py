"""Testing helpers for strategy authors: a scripted arena and the strategy contract suite.

- :class:`ScriptedArena`: an arena whose every answer is written in advance
  (:mod:`o2o_select.testing.arena`).
- :func:`check_strategy` and :data:`CHECKS`: the contract every registered
  strategy passes, and a user's own strategy can run
  (:mod:`o2o_select.testing.contract`).

The ``budget`` check needs hypothesis (in the ``dev`` extra), imported only
when that check runs; nothing here needs pytest, and nothing imports torch,
gymnasium or d3rlpy.
"""

from __future__ import annotations

from o2o_select.testing.arena import ScriptedArena
from o2o_select.testing.contract import (
    CHECKS,
    SCENARIOS,
    ContractViolation,
    Scenario,
    StrategyFactory,
    check_budget,
    check_determinism,
    check_history,
    check_minimum,
    check_resume,
    check_strategy,
)

__all__ = [
    "CHECKS",
    "SCENARIOS",
    "ContractViolation",
    "Scenario",
    "ScriptedArena",
    "StrategyFactory",
    "check_budget",
    "check_determinism",
    "check_history",
    "check_minimum",
    "check_resume",
    "check_strategy",
]

"""o2o-select: adaptive policy selection and fine-tuning under interaction budgets.

The public API (imported lazily, so ``import o2o_select`` stays light)::

    sel = o2o_select.create_selection({"cql": 41.0, "iql": 38.5}, behavior_value=30.0,
                                      budget=40_000, finetune_steps=5_000, eval_steps=5_000)
    action = sel.ask()          # FineTuneAction / EvaluateAction / Done, charged
    sel.tell(action, o2o_select.EvaluateResult(action.steps, returns=[...]))

The package is layered:

* :mod:`o2o_select.core` -- the decision core (forecast models, strategies,
  budget ledger, curve banks, the ask/tell :class:`Selection`).  Pure
  numpy/arch; no torch, no gymnasium.
* :mod:`o2o_select.rl` -- the RL backend on d3rlpy (datasets, candidate pool,
  OPE, fine-tuning, evaluation).  Needs the ``rl`` extra.
* :mod:`o2o_select.experiments` -- replay, tables, figures and live runs.
* :mod:`o2o_select.cli` -- the ``o2o`` command.
* :mod:`o2o_select.tracking` -- TensorBoard and MLflow trackers (extras).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first use).
_LAZY = {
    "create_selection": "o2o_select.api",
    "Selection": "o2o_select.core.selection",
    "SelectionError": "o2o_select.core.selection",
    "FineTuneAction": "o2o_select.core.selection",
    "EvaluateAction": "o2o_select.core.selection",
    "Done": "o2o_select.core.selection",
    "FineTuneResult": "o2o_select.core.selection",
    "EvaluateResult": "o2o_select.core.selection",
    "StepLog": "o2o_select.core.selection",
    "Tracker": "o2o_select.core.selection",
    "SelectionResult": "o2o_select.core.strategies.base",
    "Arena": "o2o_select.core.arena",
    "CandidateInfo": "o2o_select.core.arena",
    "Evaluation": "o2o_select.core.arena",
    "FineTuned": "o2o_select.core.arena",
    "BudgetLedger": "o2o_select.core.ledger",
    "O2OError": "o2o_select.core.errors",
}

__all__ = [
    "__version__",
    "create_selection",
    "Selection",
    "SelectionError",
    "FineTuneAction",
    "EvaluateAction",
    "Done",
    "FineTuneResult",
    "EvaluateResult",
    "StepLog",
    "Tracker",
    "SelectionResult",
    "Arena",
    "CandidateInfo",
    "Evaluation",
    "FineTuned",
    "BudgetLedger",
    "O2OError",
]

if TYPE_CHECKING:
    from o2o_select.api import create_selection
    from o2o_select.core.arena import Arena, CandidateInfo, Evaluation, FineTuned
    from o2o_select.core.errors import O2OError
    from o2o_select.core.ledger import BudgetLedger
    from o2o_select.core.selection import (
        Done,
        EvaluateAction,
        EvaluateResult,
        FineTuneAction,
        FineTuneResult,
        Selection,
        SelectionError,
        StepLog,
        Tracker,
    )
    from o2o_select.core.strategies.base import SelectionResult


#: Submodules reachable as attributes (``o2o_select.logging.set_verbosity``, as optuna's).
_SUBMODULES = ("logging", "tracking")


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562)."""
    if name in _SUBMODULES:
        return importlib.import_module(f"o2o_select.{name}")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'o2o_select' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

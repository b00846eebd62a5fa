"""Selection strategies behind one ask/tell interface, selectable by name."""

from __future__ import annotations

from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.core.strategies.aops import AOPS, AOPSConfig
from o2o_select.core.strategies.base import (
    Action,
    Evaluate,
    FineTune,
    FineTuned,
    Outcome,
    Problem,
    SelectionResult,
    Strategy,
    deployments,
    problem_for,
    run_strategy,
)
from o2o_select.core.strategies.baselines import FT, OE, OPE, Best
from o2o_select.core.strategies.cover import CoverConfig, CoverThenCommit
from o2o_select.core.strategies.etc import ETCConfig, ExploreThenCommit
from o2o_select.core.strategies.gate import DatasetGate, GateConfig, dataset_quality
from o2o_select.core.strategies.halving import HalvingConfig, SuccessiveHalving
from o2o_select.core.strategies.ours import (
    Ours,
    OursConfig,
    OursExplore,
    OursRepaired,
    RepairedConfig,
    queue_key,
)
from o2o_select.core.strategies.records import (
    EvaluatedStep,
    FineTunedStep,
    HistoryStep,
    IterationStep,
    OursStep,
    TrackedStep,
    step_from_dict,
    step_to_dict,
)
from o2o_select.core.strategies.rucbe import RUCBE, RUCBEConfig

#: Registry: name -> class.  ``best`` needs an oracle (curve banks only).
STRATEGIES: dict[str, type[Strategy]] = {
    c.name: c
    for c in (
        OPE,
        Best,
        OE,
        FT,
        Ours,
        OursExplore,
        OursRepaired,
        ExploreThenCommit,
        CoverThenCommit,
        SuccessiveHalving,
        RUCBE,
        AOPS,
        DatasetGate,
    )
}
# After the registry: the recommended settings are validated against it (gate's arms).
from o2o_select.core.strategies.recommended import (  # noqa: E402
    RECOMMENDED,
    RECOMMENDED_CONFIG,
)

#: ``recommended`` always names the strategy (and settings) the evidence favours;
#: scripts that use it keep working when a better one replaces it.
STRATEGIES["recommended"] = STRATEGIES[RECOMMENDED]
#: The paper's column order.
PAPER_ORDER = ("ope", "best", "oe", "ft", "ours")


def make_strategy(name: str, **kwargs: Any) -> Strategy:
    """Instantiate a strategy by registry name (``ours`` takes ``config=OursConfig(...)``).

    ``recommended`` builds :data:`RECOMMENDED` with :data:`RECOMMENDED_CONFIG`
    (``None`` for a strategy without settings) unless a ``config`` is given.
    """
    try:
        cls = STRATEGIES[name.lower()]
    except KeyError:
        raise O2OError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}") from None
    if "config" not in kwargs and name.lower() == "recommended" and RECOMMENDED_CONFIG is not None:
        kwargs["config"] = RECOMMENDED_CONFIG
    return cls(**kwargs)


def default_settings(name: str) -> Any:
    """The settings strategy ``name`` runs with when none are given (``None``: it has none).

    ``recommended``'s are :data:`RECOMMENDED_CONFIG`; any other's its config class's defaults.
    """
    cls = STRATEGIES[name.lower()]
    if name.lower() == "recommended" and RECOMMENDED_CONFIG is not None:
        return RECOMMENDED_CONFIG
    return None if cls.config_class is None else cls.config_class()


def minimum_budget(name: str, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
    """The smallest budget strategy ``name`` can use."""
    make_strategy(name)  # unknown names fail here
    return STRATEGIES[name.lower()].minimum_budget(finetune_steps, eval_steps, n_candidates)


__all__ = [
    "default_settings",
    "DatasetGate",
    "GateConfig",
    "dataset_quality",
    "AOPS",
    "AOPSConfig",
    "CoverConfig",
    "CoverThenCommit",
    "FT",
    "OE",
    "OPE",
    "RECOMMENDED",
    "RECOMMENDED_CONFIG",
    "RUCBE",
    "STRATEGIES",
    "PAPER_ORDER",
    "Action",
    "Best",
    "ETCConfig",
    "Evaluate",
    "EvaluatedStep",
    "ExploreThenCommit",
    "HalvingConfig",
    "RUCBEConfig",
    "SuccessiveHalving",
    "minimum_budget",
    "OursRepaired",
    "RepairedConfig",
    "FineTune",
    "FineTuned",
    "FineTunedStep",
    "HistoryStep",
    "IterationStep",
    "Ours",
    "OursConfig",
    "OursExplore",
    "OursStep",
    "Outcome",
    "Problem",
    "SelectionResult",
    "Strategy",
    "TrackedStep",
    "deployments",
    "make_strategy",
    "problem_for",
    "queue_key",
    "run_strategy",
    "step_from_dict",
    "step_to_dict",
]

"""Selection strategies behind one ask/tell interface, selectable by name."""

from __future__ import annotations

from typing import Any

from o2o_select.core.errors import O2OError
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
from o2o_select.core.strategies.ours import Ours, OursConfig, OursExplore, queue_key

#: Registry: name -> class.  ``best`` needs an oracle (curve banks only).
STRATEGIES: dict[str, type[Strategy]] = {c.name: c for c in (OPE, Best, OE, FT, Ours, OursExplore)}
#: The paper's column order.
PAPER_ORDER = ("ope", "best", "oe", "ft", "ours")


def make_strategy(name: str, **kwargs: Any) -> Strategy:
    """Instantiate a strategy by registry name (``ours`` takes ``config=OursConfig(...)``)."""
    try:
        cls = STRATEGIES[name.lower()]
    except KeyError:
        raise O2OError(
            f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}"
        ) from None
    return cls(**kwargs)


__all__ = [
    "FT", "OE", "OPE", "STRATEGIES", "PAPER_ORDER", "Action", "Best", "Evaluate",
    "FineTune", "FineTuned", "Ours", "OursConfig", "OursExplore", "Outcome", "Problem",
    "SelectionResult", "Strategy", "deployments", "make_strategy", "problem_for", "queue_key", "run_strategy",
]

"""The registry of usable d3rlpy algorithms and their config defaults."""

from __future__ import annotations

import dataclasses
import logging
import re
from functools import lru_cache
from typing import Any

from o2o_select.core.errors import O2OError

#: The paper's four algorithm families.
PAPER_ALGOS = ("AWAC", "IQL", "CalQL", "ReBRAC")


def quiet_d3rlpy() -> None:
    """Import d3rlpy and silence its structlog output below ERROR.

    d3rlpy configures structlog at import; re-configuring afterwards wins.
    """
    import d3rlpy  # noqa: F401
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))


@lru_cache(maxsize=1)
def _algo_registry() -> dict[str, tuple[str, Any]]:
    """Lower-cased, punctuation-free name -> (class name, Config class) of usable algos."""
    quiet_d3rlpy()
    import d3rlpy.algos as algos
    from d3rlpy.algos.qlearning.base import QLearningAlgoBase
    from d3rlpy.constants import ActionSpace

    reg: dict[str, tuple[str, Any]] = {}
    for attr in dir(algos):
        if not attr.endswith("Config") or attr == "Config":
            continue
        cfg_cls = getattr(algos, attr)
        try:
            algo = cfg_cls().create(device="cpu:0")
        except Exception:  # base classes and algos needing arguments are not candidates
            continue
        # the pipeline needs fit_online, predict_value and continuous actions
        if not isinstance(algo, QLearningAlgoBase):
            continue
        if algo.get_action_type() != ActionSpace.CONTINUOUS:
            continue
        name = attr[: -len("Config")]
        reg[_norm(name)] = (name, cfg_cls)
    return reg


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower().replace("+", "plus"))


def resolve_algo(name: str) -> tuple[str, Any]:
    """``(class name, Config class)`` of a d3rlpy algorithm, case-insensitively.

    Raises
    ------
    O2OError
        If no continuous-action Q-learning algorithm of d3rlpy has that name.
    """
    key = _norm(name.removesuffix("Config").removesuffix("config"))
    reg = _algo_registry()
    if key not in reg:
        known = ", ".join(sorted(v[0] for v in reg.values()))
        raise O2OError(f"unknown algorithm {name!r}; known: {known}")
    return reg[key]


def config_fields(algo: str) -> dict[str, Any]:
    """Config field name -> d3rlpy default value for ``algo``."""
    cfg = resolve_algo(algo)[1]()
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def learning_rate_fields(algo: str) -> list[str]:
    """The config fields of ``algo`` whose names end in ``learning_rate``."""
    return [k for k in config_fields(algo) if k.endswith("learning_rate")]

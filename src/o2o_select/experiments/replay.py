"""Replay strategies on recorded curve banks and aggregate the paper's scores.

One record per (bank, budget, strategy, seed).  Strategies replayed on the
same (bank, seed) share common random numbers: each gets a generator seeded
identically from the seed and the bank's file name, so paired comparisons
are not blurred by evaluation-draw noise.
"""

from __future__ import annotations

import copy
import math
import os
import warnings
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank import BankArena, BankError, CurveBank, load_bank
from o2o_select.core.errors import BudgetError, ForecastFallbackWarning, O2OError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import (
    STRATEGIES,
    OursConfig,
    Strategy,
    deployments,
    make_strategy,
    run_strategy,
    step_to_dict,
)


@dataclass(frozen=True)
class ReplaySpec:
    """What to replay: budgets, seeds, strategies and Algorithm 1's settings."""

    budgets: tuple[int, ...]
    seeds: tuple[int, ...]
    strategies: tuple[str, ...] = ("ope", "best", "oe", "ft", "ours")
    ours: OursConfig = field(default_factory=OursConfig)
    #: Candidate field that ranks the pool: ``ope`` (the format's field) or an
    #: extra numeric field such as ``fqe`` or ``critic`` (banks built by
    #: ``o2o bank build`` store both).
    ope_field: str = "ope"
    #: Named variants: label -> (registry name, config), usable in ``strategies``
    #: (e.g. ``"halving/s4": ("halving", HalvingConfig(shortlist=4))``).
    variants: dict[str, tuple[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for label, (name, _) in self.variants.items():
            if name not in STRATEGIES:
                raise O2OError(
                    f"variant {label!r}: unknown strategy {name!r}; "
                    f"choose from {', '.join(STRATEGIES)}"
                )
        for s in self.strategies:
            if s not in STRATEGIES and s not in self.variants:
                raise O2OError(f"unknown strategy {s!r}; choose from {', '.join(STRATEGIES)}")
        if not self.budgets:
            raise O2OError("give at least one --budget")
        if not self.seeds:
            raise O2OError("give at least one seed")
        for b in self.budgets:
            if b <= 0:
                raise BudgetError(f"budget must be a positive integer, got {b}")


def replay_seed(seed: int, bank_name: str, stream: int = 0) -> np.random.Generator:
    """The generator for (seed, bank): identical for every strategy.

    ``stream`` 0 drives the arena's evaluation draws, 1 the strategy's own
    randomness (forecast simulations).
    """
    return np.random.default_rng([int(seed), zlib.crc32(bank_name.encode()), stream])


def check_bank_for(
    bank: CurveBank,
    budget: int,
    strategies: Sequence[str],
    variants: dict[str, tuple[str, Any]] | None = None,
) -> None:
    """Refuse a (bank, budget) pair that the format or a strategy cannot use."""
    where = bank.path or bank.env
    bank.check_budget(budget)
    for s in strategies:
        name = (variants or {}).get(s, (s, None))[0]
        msg = STRATEGIES[name].budget_shortfall(
            budget, bank.finetune_steps, bank.eval_steps, len(bank.candidates), label=s
        )
        if msg is not None:
            raise BudgetError(f"{where}: {msg}")
        if "probe_actions" in STRATEGIES[name].needs and any(
            "probe_actions" not in c.extra for c in bank.candidates
        ):
            raise BankError(
                f"{where}: strategy {s!r} needs probe_actions (greedy actions on dataset "
                "states), which this bank does not record"
            )


def _strategy(label: str, spec: ReplaySpec) -> Strategy:
    if label in spec.variants:
        name, config = spec.variants[label]
        return make_strategy(name, config=config)
    return (
        make_strategy(label, config=spec.ours)
        if STRATEGIES[label].takes_forecast_config
        else make_strategy(label)
    )


def rank_by(bank: CurveBank, field_name: str) -> CurveBank:
    """``bank`` with each candidate's ``ope`` taken from the extra field ``field_name``."""
    if field_name == "ope":
        return bank
    ranked = copy.copy(bank)
    ranked.candidates = []
    for i, c in enumerate(bank.candidates):
        v = c.extra.get(field_name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise BankError(
                f"{bank.where}: candidate {i} ({c.name}): no finite number in field "
                f"{field_name!r} to rank by (got {v!r})"
            )
        cc = copy.copy(c)
        cc.ope = float(v)
        ranked.candidates.append(cc)
    return ranked


def replay_bank(bank: CurveBank, spec: ReplaySpec) -> list[dict[str, Any]]:
    """Replay every (budget, strategy, seed) of ``spec`` on one bank."""
    name = Path(bank.path).name if bank.path else f"{bank.env}-{bank.dataset}"
    bank = rank_by(bank, spec.ope_field)
    records = []
    for budget in spec.budgets:
        check_bank_for(bank, budget, spec.strategies, spec.variants)
        oracle = bank.oracle_value(budget)
        for strat in spec.strategies:
            for seed in spec.seeds:
                arena = BankArena(bank, BudgetLedger(budget), replay_seed(seed, name))
                with warnings.catch_warnings():
                    # Fallbacks are recorded per iteration in the history.
                    warnings.simplefilter("ignore", ForecastFallbackWarning)
                    res = run_strategy(_strategy(strat, spec), arena, replay_seed(seed, name, 1))
                if res.spent > budget:  # pragma: no cover - the ledger forbids it
                    raise RuntimeError(f"{strat} spent {res.spent} > {budget}")
                value = bank.true_value(res.candidate, res.checkpoint)
                records.append(
                    {
                        "bank": name,
                        "env": bank.env,
                        "dataset": bank.dataset,
                        "bank_seed": bank.seed,
                        "strategy": strat,
                        "seed": seed,
                        "budget": budget,
                        "score": bank.normalised_score(value, budget),
                        "value": value,
                        "oracle_value": oracle,
                        "estimate": res.estimate,
                        "selected": {"candidate": res.name, "checkpoint": res.checkpoint},
                        "spent": res.spent,
                        "deployments": deployments(res.history),
                        "history": [step_to_dict(h) for h in res.history],
                    }
                )
    return records


def _replay_path(path: str, spec: ReplaySpec) -> list[dict[str, Any]]:
    return replay_bank(load_bank(path), spec)


def replay(
    paths: Sequence[str],
    spec: ReplaySpec,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Replay ``spec`` on every bank in ``paths``; banks run in parallel processes.

    Banks are loaded and checked up front, so a bad file or a bank too short
    for a budget fails before any work starts.
    """
    if not paths:
        raise O2OError("give at least one curve bank")
    for p in paths:
        bank = rank_by(load_bank(p), spec.ope_field)
        for b in spec.budgets:
            check_bank_for(bank, b, spec.strategies, spec.variants)
    workers = workers or min(len(paths), os.cpu_count() or 1)
    out: list[dict[str, Any]] = []
    if workers <= 1 or len(paths) == 1:
        for p in paths:
            out.extend(_replay_path(p, spec))
            if progress:
                progress(p)
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for p, recs in zip(paths, pool.map(_replay_path, paths, [spec] * len(paths)), strict=True):
            out.extend(recs)
            if progress:
                progress(p)
    return out

"""The score-versus-budget sweep: the budgets every bank affords, replayed in one pass."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Callable, Sequence
from typing import Any

from o2o_select.core.bank import CurveBank
from o2o_select.core.errors import O2OError
from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.replay import ReplaySpec, check_bank_for, replay_runs


def max_budget(bank: CurveBank) -> int:
    """Largest budget the bank affords: ``floor(N / finetune_steps) + 1 <= n_checkpoints``."""
    return bank.n_checkpoints * bank.finetune_steps - 1


def sweep_iterations(
    bank: CurveBank, strategies: Sequence[str], variants: dict[str, tuple[str, Any]] | None = None
) -> list[int]:
    """Iteration counts ``k`` of the score-versus-budget sweep on ``bank``.

    Budgets are ``k * (finetune_steps + eval_steps)`` for ``k = 2 ..
    floor(max_budget / (finetune_steps + eval_steps))`` (:func:`max_budget`),
    keeping those every strategy can use (:func:`check_bank_for`) and whose
    normaliser is defined (oracle above the random value).

    Parameters
    ----------
    bank
        The curve bank.
    strategies
        Strategies to be replayed.
    variants
        Named variants among ``strategies`` (:attr:`ReplaySpec.variants`).

    Returns
    -------
    list of int
        The ``k`` values, ascending (possibly empty).
    """
    step = bank.finetune_steps + bank.eval_steps
    out = []
    for k in range(2, max_budget(bank) // step + 1):
        try:
            check_bank_for(bank, k * step, strategies, variants)
        except O2OError:
            continue
        if bank.oracle_value(k * step) > bank.random_value:
            out.append(k)
    return out


def replay_with_sweep(
    banks: Sequence[CurveBank],
    spec: ReplaySpec,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    include_main: bool = True,
) -> tuple[list[ReplayRecord], list[ReplayRecord]]:
    """Replay ``spec`` on ``banks`` and at the sweep budgets, in one pass per bank.

    The sweep uses the iteration counts ``k`` every bank allows
    (:func:`sweep_iterations`); a bank is replayed at its own ``k * (finetune +
    eval)``.  Budgets shared by ``spec`` and the sweep are replayed once.

    Parameters
    ----------
    banks
        Loaded banks (their ``path`` is replayed).
    spec
        Budgets, seeds, strategies and Algorithm 1's settings of the main tables.
    workers, progress
        As for :func:`~o2o_select.experiments.replay.replay_runs`.
    include_main
        Whether to replay ``spec.budgets`` too; ``False`` replays the sweep
        only (the records come from elsewhere) and returns no records.

    Returns
    -------
    tuple
        ``(records, sweep)``: the records at ``spec.budgets``, and the sweep's
        records, each with its :attr:`~ReplayRecord.iterations` (``k``) set.
    """
    ks = sorted(
        set.intersection(*(set(sweep_iterations(b, spec.strategies, spec.variants)) for b in banks))
    )
    groups: dict[int, list[str]] = defaultdict(list)
    for b in banks:
        if not b.path:
            raise O2OError(f"{b.where}: the sweep replays banks from files; this one has no path")
        groups[b.finetune_steps + b.eval_steps].append(str(b.path))
    records: list[ReplayRecord] = []
    sweep: list[ReplayRecord] = []
    for step, paths in groups.items():
        k_of = {k * step: k for k in ks}
        budgets = tuple(sorted((set(spec.budgets) if include_main else set()) | set(k_of)))
        if not budgets:
            continue
        sub = ReplaySpec(
            budgets=budgets,
            seeds=spec.seeds,
            strategies=spec.strategies,
            ours=spec.ours,
            ope_field=spec.ope_field,
            variants=spec.variants,
        )
        for r in replay_runs(paths, sub, workers=workers, progress=progress):
            if include_main and r.budget in spec.budgets:
                records.append(r)
            if r.budget in k_of:
                sweep.append(dataclasses.replace(r, iterations=k_of[r.budget]))
    return records, sweep

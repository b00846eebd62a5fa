"""The score-versus-budget sweep: the budgets every bank affords, replayed in one pass."""

from __future__ import annotations

import dataclasses
import os
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from o2o_select.core.bank import CurveBank
from o2o_select.core.errors import O2OError
from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.replay import ReplaySpec, check_bank_for, replay_runs


def bank_labels(paths: Sequence[str | os.PathLike[str]]) -> dict[str, str]:
    """A unique label per bank file: its name, or its shortest path suffix telling it apart.

    Replay records name their bank by file name; banks sharing one (an experiment's
    ``pairs/*/bank.json.gz``) are told apart by as many parent folders as it takes.

    Parameters
    ----------
    paths
        Bank files, as given.

    Returns
    -------
    dict of str to str
        ``str(path)`` -> label: ``bank.json.gz`` where that name is unique, else e.g.
        ``hopper-medium/bank.json.gz``.

    Raises
    ------
    O2OError
        If one file is given twice (under any spelling of its path).
    """
    resolved = {str(p): Path(p).resolve().parts for p in paths}
    seen: dict[tuple[str, ...], str] = {}
    for p, parts in resolved.items():
        if parts in seen:
            raise O2OError(f"{p}: the same bank as {seen[parts]}, given twice")
        seen[parts] = p
    labels = {}
    for p, parts in resolved.items():
        others = [q for o, q in resolved.items() if o != p]
        k = 1
        while any(q[-k:] == parts[-k:] for q in others):
            k += 1
        labels[p] = "/".join(parts[-k:])
    return labels


def replay_labelled(
    paths: Sequence[str],
    spec: ReplaySpec,
    labels: dict[str, str] | None = None,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[ReplayRecord]:
    """:func:`~o2o_select.experiments.replay.replay_runs`, each record's ``bank`` its label.

    ``labels`` maps a path to its label (:func:`bank_labels`); paths it does not name keep
    their file name.  Replay seeds still come from the file name, so a bank replays the
    same whatever its label.
    """
    recs = replay_runs(paths, spec, workers=workers, progress=progress)
    if not labels:
        return recs
    # replay returns each bank's records together, in the order of ``paths``, and as many
    # per bank as the spec has (budget, strategy, seed) triples.
    n = len(spec.budgets) * len(spec.strategies) * len(spec.seeds)
    if len(recs) != n * len(paths):  # pragma: no cover - replay's contract
        raise RuntimeError(f"replay returned {len(recs)} records for {len(paths)} banks x {n}")
    out = []
    for k, p in enumerate(paths):
        for r in recs[k * n : (k + 1) * n]:
            if r.bank != Path(p).name:  # pragma: no cover - replay's contract
                raise RuntimeError(f"record of {r.bank} where {p} was expected")
            out.append(dataclasses.replace(r, bank=labels.get(p, r.bank)))
    return out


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
    labels: dict[str, str] | None = None,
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
    labels
        Each bank path's label in the records' ``bank`` (:func:`bank_labels`);
        default: the file name.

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
        for r in replay_labelled(paths, sub, labels, workers=workers, progress=progress):
            if include_main and r.budget in spec.budgets:
                records.append(r)
            if r.budget in k_of:
                sweep.append(dataclasses.replace(r, iterations=k_of[r.budget]))
    return records, sweep

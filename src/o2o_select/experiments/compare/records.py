"""Replay records on the page: checks, strategy order and labels, the score arrays."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from o2o_select.core import escape
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies import PAPER_ORDER, STRATEGIES
from o2o_select.experiments.records import REQUIRED_KEYS, TEXT_KEYS, ReplayRecord
from o2o_select.experiments.tables import LABELS

__all__ = [
    "ORACLE_MARK",
    "REQUIRED_KEYS",
    "TEXT_KEYS",
    "check_records",
    "is_oracle",
    "label",
    "md_label",
    "plot_label",
    "score_grid",
    "strategy_order",
]

#: Mark of strategies that use the oracle.
ORACLE_MARK = "†"


def is_oracle(strategy: str) -> bool:
    """Whether ``strategy`` uses the oracle (true values), i.e. is a reference only."""
    return strategy in STRATEGIES and STRATEGIES[strategy].needs_oracle


def label(strategy: str) -> str:
    """Display name of ``strategy``, with :data:`ORACLE_MARK` for oracle strategies."""
    return LABELS.get(strategy, strategy) + (ORACLE_MARK if is_oracle(strategy) else "")


def md_label(strategy: str) -> str:
    """:func:`label` escaped for a markdown page (a strategy name is free text)."""
    return escape.markdown(label(strategy))


def plot_label(strategy: str) -> str:
    """:func:`label` escaped for a matplotlib legend (``$`` never starts mathtext)."""
    return escape.plot_text(label(strategy))


def check_records(records: Any, where: str = "records") -> list[ReplayRecord]:
    """``records`` as a list, refused unless it is a non-empty sequence of :class:`ReplayRecord`.

    Parse JSON records with :func:`~o2o_select.experiments.records.records_from_json`
    (which checks every field) first.

    Raises
    ------
    O2OError
        If ``records`` is empty or holds something other than a record.
    """
    out = list(records) if isinstance(records, Sequence) and not isinstance(records, str) else []
    if not out:
        raise O2OError(f"{where}: expected a non-empty list of replay records")
    for k, r in enumerate(out):
        if not isinstance(r, ReplayRecord):
            raise O2OError(
                f"{where}: record {k} is a {type(r).__name__}, not a ReplayRecord "
                "(read JSON records with ReplayRecord.from_dict)"
            )
    return out


def strategy_order(records: Sequence[ReplayRecord]) -> list[str]:
    """Strategies present in ``records``: the paper's order, then the rest alphabetically.

    The order of :func:`o2o_select.experiments.tables.table_rows`.
    """
    present = {r.strategy for r in records}
    return [s for s in PAPER_ORDER if s in present] + sorted(present - set(PAPER_ORDER))


def score_grid(
    records: Sequence[ReplayRecord], key: str, value: Any
) -> tuple[list[str], list[int], dict[str, np.ndarray]]:
    """Scores of the records with ``record[key] == value``, one array per strategy.

    The one place replay records become score arrays: each is ``(n_seeds,
    n_banks)``, rliable's ``(num_runs, num_tasks)`` (runs: replay seeds, tasks:
    banks), the layout :mod:`o2o_select.experiments.stats` takes.

    Parameters
    ----------
    records
        Replay records.
    key, value
        Selection: the records whose attribute ``key`` is ``value``, e.g.
        ``("budget", 16000)`` or ``("iterations", 4)``.

    Returns
    -------
    tuple
        ``(banks, seeds, {strategy: scores})``, banks and seeds sorted; row
        ``r`` of every array is seed ``seeds[r]``, column ``t`` bank ``banks[t]``.

    Raises
    ------
    O2OError
        If some strategy lacks, or repeats, a (bank, seed) pair: the bootstrap
        needs the same seeds x banks grid for every strategy.
    """
    sel = [r for r in records if getattr(r, key) == value]
    if not sel:
        raise O2OError(f"no records with {key} {value}")
    banks = sorted({r.bank for r in sel})
    seeds = sorted({int(r.seed) for r in sel})
    cells: dict[str, dict[tuple[str, int], float]] = defaultdict(dict)
    for r in sel:
        cell = (r.bank, int(r.seed))
        if cell in cells[r.strategy]:
            raise O2OError(
                f"{key} {value}: two records for {r.strategy} on {cell[0]}, seed {cell[1]}"
            )
        cells[r.strategy][cell] = float(r.score)
    out = {}
    for s in strategy_order(sel):
        missing = [(b, sd) for b in banks for sd in seeds if (b, sd) not in cells[s]]
        if missing:
            b, sd = missing[0]
            raise O2OError(
                f"{key} {value}: {s} has no record for {b}, seed {sd} "
                f"({len(missing)} missing); every strategy needs every bank x seed"
            )
        out[s] = np.array([[cells[s][(b, sd)] for b in banks] for sd in seeds])
    return banks, seeds, out

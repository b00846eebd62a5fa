"""Replay records: validation, strategy order and labels, per-budget score grids."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from o2o_select.core import escape
from o2o_select.core.bank.validate import MAX_MAGNITUDE
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies import PAPER_ORDER, STRATEGIES
from o2o_select.experiments.tables import LABELS

#: Keys every record must carry.
REQUIRED_KEYS = ("bank", "env", "dataset", "strategy", "seed", "budget", "score")
#: Keys whose values must be non-empty strings (they label table rows and columns).
TEXT_KEYS = ("bank", "env", "dataset", "strategy")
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


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def check_records(records: Any, where: str = "records") -> list[dict[str, Any]]:
    """Validate replay records (a list of dicts with :data:`REQUIRED_KEYS`).

    Parameters
    ----------
    records
        Candidate records, e.g. parsed from ``o2o replay --json``.
    where
        Name used in error messages (a file name).

    Returns
    -------
    list of dict
        ``records``, unchanged.

    Raises
    ------
    O2OError
        If ``records`` is not a non-empty list of records, a key is missing,
        ``bank``/``env``/``dataset``/``strategy`` is not a non-empty string,
        ``budget``/``seed`` is not an integer or ``score`` not a finite number
        within ``±MAX_MAGNITUDE``.
    """
    if not isinstance(records, list) or not records:
        raise O2OError(f"{where}: expected a non-empty JSON list of replay records")
    for k, r in enumerate(records):
        if not isinstance(r, dict):
            raise O2OError(f"{where}: record {k} is not an object")
        missing = [key for key in REQUIRED_KEYS if key not in r]
        if missing:
            raise O2OError(f"{where}: record {k} lacks {', '.join(missing)}")
        for key in TEXT_KEYS:
            if not isinstance(r[key], str) or not r[key]:
                raise O2OError(
                    f"{where}: record {k}: {key} must be a non-empty string, got {r[key]!r}"
                )
        if not _is_int(r["budget"]) or not _is_int(r["seed"]):
            raise O2OError(f"{where}: record {k}: budget and seed must be integers")
        s = r["score"]
        if (
            isinstance(s, bool)
            or not isinstance(s, int | float)
            or not math.isfinite(s)
            or abs(s) > MAX_MAGNITUDE
        ):
            raise O2OError(
                f"{where}: record {k}: score must be a finite number within ±{MAX_MAGNITUDE:.0e},"
                f" got {s!r}"
            )
    return records


def strategy_order(records: Sequence[dict[str, Any]]) -> list[str]:
    """Strategies present in ``records``: the paper's order, then the rest alphabetically.

    The order of :func:`o2o_select.experiments.tables.table_rows`.
    """
    present = {r["strategy"] for r in records}
    return [s for s in PAPER_ORDER if s in present] + sorted(present - set(PAPER_ORDER))


def score_grid(
    records: Sequence[dict[str, Any]], key: str, value: Any
) -> tuple[list[str], list[int], dict[str, np.ndarray]]:
    """Scores of the records with ``record[key] == value`` as ``(n_banks, n_seeds)`` arrays.

    Parameters
    ----------
    records
        Replay records.
    key, value
        Selection, e.g. ``("budget", 16000)``.

    Returns
    -------
    tuple
        ``(banks, seeds, {strategy: scores})``, banks and seeds sorted; row
        ``t`` of every array is bank ``banks[t]``, column ``r`` seed ``seeds[r]``.

    Raises
    ------
    O2OError
        If some strategy lacks, or repeats, a (bank, seed) pair: the bootstrap
        needs the same banks x seeds grid for every strategy.
    """
    sel = [r for r in records if r[key] == value]
    if not sel:
        raise O2OError(f"no records with {key} {value}")
    banks = sorted({r["bank"] for r in sel})
    seeds = sorted({int(r["seed"]) for r in sel})
    cells: dict[str, dict[tuple[str, int], float]] = defaultdict(dict)
    for r in sel:
        cell = (r["bank"], int(r["seed"]))
        if cell in cells[r["strategy"]]:
            raise O2OError(
                f"{key} {value}: two records for {r['strategy']} on {cell[0]}, seed {cell[1]}"
            )
        cells[r["strategy"]][cell] = float(r["score"])
    out = {}
    for s in strategy_order(sel):
        missing = [(b, sd) for b in banks for sd in seeds if (b, sd) not in cells[s]]
        if missing:
            b, sd = missing[0]
            raise O2OError(
                f"{key} {value}: {s} has no record for {b}, seed {sd} "
                f"({len(missing)} missing); every strategy needs every bank x seed"
            )
        out[s] = np.array([[cells[s][(b, sd)] for sd in seeds] for b in banks])
    return banks, seeds, out

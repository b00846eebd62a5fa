"""Replay records: one frozen :class:`ReplayRecord` per (bank, budget, strategy, seed).

:func:`~o2o_select.experiments.replay.replay_bank` makes them; tables, the
comparison page, the strategy CV and the results page read their attributes.
Their JSON form is :meth:`ReplayRecord.to_dict` alone, and
:meth:`ReplayRecord.from_dict` reads it back (with one-line errors naming the
file, the record and the field), so the files written from records -- the
replay caches (``records-all.json.gz``, a report's ``replays.json.gz``),
``o2o replay --json``, a comparison's ``records.json`` -- keep the keys and
key order they had when records were dictionaries.

Older files hold fewer keys (no ``ranking`` before OPE rankings could be
chosen; only the seven of :data:`REQUIRED_KEYS` in slim record files): a key
a file lacks is ``None`` on the record and absent again from its
:meth:`~ReplayRecord.to_dict`.  The two keys whose value may be ``null``
travel with another: ``estimate`` is written where ``selected`` is,
``ranking_rho`` where ``ranking`` is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from o2o_select.core.bank.validate import MAX_MAGNITUDE
from o2o_select.core.errors import O2OError

__all__ = [
    "REQUIRED_KEYS",
    "TEXT_KEYS",
    "ReplayRecord",
    "Selection",
    "records_from_json",
    "records_to_json",
]

#: Keys every record must carry.
REQUIRED_KEYS = ("bank", "env", "dataset", "strategy", "seed", "budget", "score")
#: Keys whose values must be non-empty strings (they label table rows and columns).
TEXT_KEYS = ("bank", "env", "dataset", "strategy")


@dataclass(frozen=True)
class Selection:
    """The checkpoint a strategy returned: candidate name and checkpoint index."""

    candidate: str
    checkpoint: int

    def to_dict(self) -> dict[str, Any]:
        """``{"candidate": ..., "checkpoint": ...}``."""
        return {"candidate": self.candidate, "checkpoint": self.checkpoint}


@dataclass(frozen=True)
class ReplayRecord:
    """One replay of one strategy on one bank at one budget with one seed.

    Attributes
    ----------
    bank : str
        The bank's file name (or ``ENV-DATASET`` for a bank without a file).
    env, dataset : str
        The bank's environment and dataset.
    strategy : str
        The strategy's label (a registry name or a variant's label, e.g.
        ``halving/shortlist=4,...``; ``<family>-cv`` in the strategy CV's
        records, see :attr:`setting`).
    seed : int
        The replay seed.
    budget : int
        The online budget N (transitions); in a strategy-CV report over banks of
        different step sizes, the budget tier (1: J/2, 2: J).
    score : float
        Normalised score of the selected checkpoint at this budget.
    bank_seed : int or None
        The seed the bank was built with.
    value, oracle_value : float or None
        True value of the selected checkpoint; the bank's oracle at this budget.
    estimate : float or None
        The strategy's own estimate of its pick (``None`` where it has none).
    selected : Selection or None
        The checkpoint the strategy returned.
    spent : int or None
        Budget spent (never above ``budget``).
    ranking : str or None
        What ranked the pool (:attr:`~o2o_select.experiments.replay.ReplaySpec.ope_field`).
    ranking_rho : float or None
        Its Spearman correlation with the true pretrained values on this bank
        (``None`` where undefined).
    deployments : int or None
        How many distinct policies the run deployed.
    history : tuple of dict or None
        The run's steps, each as :func:`~o2o_select.core.strategies.step_to_dict`
        writes it; ``None`` in kept replays (caches and reports drop it).
    iterations : int or None
        The score-versus-budget sweep's ``k`` (budget ``k x (fine-tune + evaluation
        steps)``), on sweep records only.
    tier : str or None
        The strategy CV's budget tier, ``"low"`` (J/2) or ``"high"`` (J).
    setting : str or None
        On a strategy-CV record relabelled ``<family>-cv``: the variant label
        chosen for its bank's environment.
    """

    bank: str
    env: str
    dataset: str
    strategy: str
    seed: int
    budget: int
    score: float
    bank_seed: int | None = None
    value: float | None = None
    oracle_value: float | None = None
    estimate: float | None = None
    selected: Selection | None = None
    spent: int | None = None
    ranking: str | None = None
    ranking_rho: float | None = None
    deployments: int | None = None
    history: tuple[dict[str, Any], ...] | None = None
    iterations: int | None = None
    tier: str | None = None
    setting: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record's JSON object, keys in the order the files have always had.

        ``bank, env, dataset, bank_seed, strategy, seed, budget, score, value,
        oracle_value, estimate, selected, spent, ranking, ranking_rho,
        deployments, history, iterations, tier, setting``; a ``None`` field is
        left out, except ``estimate`` (written where ``selected`` is) and
        ``ranking_rho`` (where ``ranking`` is).
        """
        d: dict[str, Any] = {"bank": self.bank, "env": self.env, "dataset": self.dataset}
        if self.bank_seed is not None:
            d["bank_seed"] = self.bank_seed
        d.update(strategy=self.strategy, seed=self.seed, budget=self.budget, score=self.score)
        for k in ("value", "oracle_value"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.selected is not None:
            d["estimate"] = self.estimate
            d["selected"] = self.selected.to_dict()
        if self.spent is not None:
            d["spent"] = self.spent
        if self.ranking is not None:
            d["ranking"] = self.ranking
            d["ranking_rho"] = self.ranking_rho
        if self.deployments is not None:
            d["deployments"] = self.deployments
        if self.history is not None:
            d["history"] = [dict(h) for h in self.history]
        for k in ("iterations", "tier", "setting"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str = "record") -> ReplayRecord:
        """The record of a JSON object written by :meth:`to_dict` (or an older, slimmer one).

        Values are kept as parsed (an integer score stays an integer), so
        ``to_dict`` writes the object back unchanged; keys other than the
        record's fields are ignored.

        Parameters
        ----------
        d
            The parsed JSON object.
        where
            Where it came from, for error messages (``FILE: record K``).

        Raises
        ------
        O2OError
            One line naming ``where`` and the field: not an object, a key of
            :data:`REQUIRED_KEYS` missing, ``bank``/``env``/``dataset``/
            ``strategy`` not a non-empty string, ``budget``/``seed`` not an
            integer, ``score`` not a finite number within ``±MAX_MAGNITUDE``,
            an optional field of the wrong type, or ``estimate`` without
            ``selected`` (or ``ranking_rho`` without ``ranking``).
        """
        if not isinstance(d, Mapping):
            raise O2OError(f"{where} is not an object")
        missing = [key for key in REQUIRED_KEYS if key not in d]
        if missing:
            raise O2OError(f"{where} lacks {', '.join(missing)}")
        for key in TEXT_KEYS:
            _text(d[key], where, key)
        if not _is_int(d["budget"]) or not _is_int(d["seed"]):
            raise O2OError(f"{where}: budget and seed must be integers")
        s = d["score"]
        if not _is_number(s) or not math.isfinite(s) or abs(s) > MAX_MAGNITUDE:
            raise O2OError(
                f"{where}: score must be a finite number within ±{MAX_MAGNITUDE:.0e}, got {s!r}"
            )
        for key, partner in (("estimate", "selected"), ("ranking_rho", "ranking")):
            if key in d and partner not in d:
                raise O2OError(f"{where}: {key} without {partner}")
        kw: dict[str, Any] = {k: d[k] for k in REQUIRED_KEYS}
        for key in ("bank_seed", "spent", "deployments", "iterations"):
            if d.get(key) is not None:
                if not _is_int(d[key]):
                    raise O2OError(f"{where}: {key} must be an integer, got {d[key]!r}")
                kw[key] = d[key]
        for key in ("value", "oracle_value", "estimate", "ranking_rho"):
            if d.get(key) is not None:
                if not _is_number(d[key]):
                    raise O2OError(f"{where}: {key} must be a number, got {d[key]!r}")
                kw[key] = d[key]
        for key in ("ranking", "tier", "setting"):
            if d.get(key) is not None:
                kw[key] = _text(d[key], where, key)
        if "selected" in d:
            kw["selected"] = _selection(d["selected"], where)
        if d.get("history") is not None:
            h = d["history"]
            if not isinstance(h, list) or not all(isinstance(x, Mapping) for x in h):
                raise O2OError(f"{where}: history must be a list of objects")
            kw["history"] = tuple(dict(x) for x in h)
        return cls(**kw)


_INTS = (int, np.integer)
_NUMBERS = (int, float, np.integer, np.floating)


def _is_int(x: Any) -> bool:
    return isinstance(x, _INTS) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, _NUMBERS) and not isinstance(x, bool)


def _text(x: Any, where: str, key: str) -> str:
    if not isinstance(x, str) or not x:
        raise O2OError(f"{where}: {key} must be a non-empty string, got {x!r}")
    return x


def _selection(x: Any, where: str) -> Selection:
    if (
        not isinstance(x, Mapping)
        or not isinstance(x.get("candidate"), str)
        or not _is_int(x.get("checkpoint"))
    ):
        raise O2OError(
            f"{where}: selected must be an object with a candidate name and a checkpoint index"
        )
    return Selection(x["candidate"], x["checkpoint"])


def records_from_json(obj: Any, where: str = "records") -> list[ReplayRecord]:
    """The records of a parsed JSON list (``o2o replay --json``, a ``records.json``).

    Raises
    ------
    O2OError
        If ``obj`` is not a non-empty list, or a record is malformed
        (:meth:`ReplayRecord.from_dict`; the message names ``where`` and the record).
    """
    if not isinstance(obj, list) or not obj:
        raise O2OError(f"{where}: expected a non-empty JSON list of replay records")
    return [ReplayRecord.from_dict(r, f"{where}: record {k}") for k, r in enumerate(obj)]


def records_to_json(records: Sequence[ReplayRecord]) -> list[dict[str, Any]]:
    """The records' JSON objects (:meth:`ReplayRecord.to_dict`)."""
    return [r.to_dict() for r in records]

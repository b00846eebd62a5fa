"""Typed history records: one frozen dataclass per kind of strategy step.

A strategy appends one record per step to ``Strategy.history``; records are
read by attribute and turned into JSON-ready dictionaries by
:func:`step_to_dict` alone.  A record's fields (a base class's first) are in
the order of its JSON keys, so the dictionaries (and the files written from
them) keep the keys and key order the hand-built dictionaries had.
"""

from __future__ import annotations

from dataclasses import Field, dataclass, fields
from typing import Any, ClassVar


class HistoryStep:
    """What every history record has (the subclasses are frozen dataclasses).

    Attributes
    ----------
    candidate : str
        Name of the candidate the step worked on.
    index : int
        Its index in the problem's candidates.
    checkpoint : int
        Its checkpoint after the step.
    spent : int
        Budget spent once the step was paid for.
    """

    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]
    candidate: str
    index: int
    checkpoint: int
    spent: int

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dictionary of this step (see :func:`step_to_dict`)."""
        return step_to_dict(self)


@dataclass(frozen=True)
class EvaluatedStep(HistoryStep):
    """One evaluation of a pretrained candidate (OE).

    ``estimate``, ``n_episodes`` and ``sd`` are the evaluation's mean return,
    episode count and standard deviation.
    """

    candidate: str
    index: int
    checkpoint: int
    estimate: float
    n_episodes: int
    sd: float | None
    spent: int


@dataclass(frozen=True)
class FineTunedStep(HistoryStep):
    """One fine-tuning iteration without an estimate (FT)."""

    candidate: str
    index: int
    checkpoint: int
    spent: int


@dataclass(frozen=True)
class IterationStep(HistoryStep):
    """The numbered, monitored head of :class:`OursStep` and :class:`TrackedStep`.

    Not made directly: its subclasses add their own fields after these and end
    with ``spent``.  ``estimate``, ``n_episodes`` and ``sd`` describe what was
    observed (``None``, 0, ``None`` where nothing was); ``source`` says how.
    """

    iteration: int
    candidate: str
    index: int
    checkpoint: int
    estimate: float | None
    n_episodes: int
    sd: float | None
    source: str


@dataclass(frozen=True)
class OursStep(IterationStep):
    """One iteration of Algorithm 1 (``ours`` and its variants).

    ``source`` is ``"eval"``, ``"train"`` or ``"no estimate"``; ``max_ucb`` and
    ``ucb`` are the forecast the candidate was re-queued with (``None`` and
    empty past the horizon), ``fallback`` why the configured forecast model
    did not produce them, if it did not, ``model`` what did (a model's name
    such as ``ar2-arch1``, ``"last"`` or ``"random-walk"``; ``None`` where
    nothing was forecast), and ``queue`` the candidates' names in priority
    order after the step.
    """

    max_ucb: float | None
    ucb: tuple[float, ...]
    fallback: str | None
    model: str | None
    queue: tuple[str, ...]
    spent: int


@dataclass(frozen=True)
class TrackedStep(IterationStep):
    """One step of a strategy on the shared ``Tracked`` frame (etc, cover, halving, rucbe, aops).

    ``source`` is ``"eval"``, ``"train"`` or ``"none"`` (not monitored);
    ``phase`` is the strategy's phase label (``""`` where it has none).
    """

    phase: str
    spent: int


def step_to_dict(step: HistoryStep) -> dict[str, Any]:
    """The JSON-ready dictionary of ``step``: its fields in order, tuples as lists.

    Parameters
    ----------
    step : HistoryStep
        Any history record.

    Returns
    -------
    dict
        ``{field: value}`` in the record's field order.
    """
    out: dict[str, Any] = {}
    for f in fields(step):
        v = getattr(step, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _record_classes(root: type[HistoryStep] = HistoryStep) -> list[type[HistoryStep]]:
    """Every concrete record class: ``root``'s dataclass subclasses, at any depth."""
    out: list[type[HistoryStep]] = []
    c: type[HistoryStep]
    for c in root.__subclasses__():
        if "__dataclass_fields__" in c.__dict__ and c is not IterationStep:
            out.append(c)
        out.extend(_record_classes(c))
    return out


def step_from_dict(d: dict[str, Any]) -> HistoryStep:
    """The record :func:`step_to_dict` wrote: the record class is the one with exactly its keys.

    Every frozen dataclass that subclasses :class:`HistoryStep` -- the
    project's and a user's own -- is a candidate; lists become tuples where
    the field is a tuple.

    Parameters
    ----------
    d : dict
        A history record's dictionary.

    Returns
    -------
    HistoryStep
        An instance equal to the one that was written.

    Raises
    ------
    O2OError
        If no record class, or more than one, has exactly these keys.
    """
    from o2o_select.core.errors import O2OError

    if not isinstance(d, dict):
        raise O2OError(f"a history record is a JSON object, got {type(d).__name__}")
    keys = set(d)
    match = [c for c in _record_classes() if {f.name for f in fields(c)} == keys]
    if len(match) != 1:
        which = "no record class" if not match else f"{len(match)} record classes"
        raise O2OError(f"{which} has exactly the keys {sorted(keys)}")
    cls = match[0]
    kw = {}
    for f in fields(cls):
        v = d[f.name]
        is_tuple = str(f.type).startswith(("tuple", "Tuple")) or f.type is tuple
        kw[f.name] = tuple(v) if is_tuple and isinstance(v, list) else v
    step: HistoryStep = cls(**kw)
    return step


__all__ = [
    "EvaluatedStep",
    "FineTunedStep",
    "HistoryStep",
    "IterationStep",
    "OursStep",
    "TrackedStep",
    "step_from_dict",
    "step_to_dict",
]

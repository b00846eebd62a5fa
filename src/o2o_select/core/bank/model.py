"""The curve-bank model: episodes, checkpoints, candidates, the bank, its oracle and score.

The contract is ``docs/curve-bank.md`` (format ``o2o-curve-bank/1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from o2o_select.core.checks import is_int
from o2o_select.core.errors import BankError, BudgetError

FORMAT = "o2o-curve-bank/1"


@dataclass(frozen=True, eq=False)
class Episodes:
    """Episodes of one policy: ``returns[k]`` and ``lengths[k]`` describe episode ``k``.

    ``extra`` keeps unknown fields of a ``train`` block for round trips.
    """

    returns: np.ndarray
    lengths: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "returns", np.asarray(self.returns, dtype=np.float64))
        lengths = np.asarray(self.lengths)
        if lengths.size and lengths.dtype.kind not in "iu":
            raise BankError(f"episode lengths must be integers, got dtype {lengths.dtype}")
        object.__setattr__(self, "lengths", lengths.astype(np.int64))

    def __len__(self) -> int:
        return int(self.returns.shape[0])

    @property
    def mean(self) -> float:
        """Mean return (``nan`` when there are no episodes)."""
        return float(self.returns.mean()) if len(self) else math.nan


@dataclass(frozen=True, eq=False)
class BankCheckpoint:
    """Policy ``pi^i_j``: its evaluation episodes and, for ``j >= 1``, its training episodes."""

    eval: Episodes
    train: Episodes | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def value(self) -> float:
        """True value ``v^i_j``: the mean of the evaluation returns."""
        return self.eval.mean


@dataclass(eq=False)
class BankCandidate:
    """One pretrained candidate and its checkpoints ``j = 0, 1, ...``."""

    name: str
    algo: str
    hparams: dict[str, Any]
    ope: float
    checkpoints: list[BankCheckpoint]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(eq=False)
class CurveBank:
    """A whole curve bank; ``path`` is where it was read from (for messages)."""

    env: str
    dataset: str
    seed: int | None
    finetune_steps: int
    eval_steps: int
    behavior_value: float
    random_value: float
    candidates: list[BankCandidate]
    extra: dict[str, Any] = field(default_factory=dict)
    path: str | None = None

    @property
    def where(self) -> str:
        """How messages name this bank."""
        return self.path or "<curve bank>"

    @property
    def n_candidates(self) -> int:
        """``K``."""
        return len(self.candidates)

    @property
    def n_checkpoints(self) -> int:
        """``J``: checkpoints per candidate (the same for all)."""
        return len(self.candidates[0].checkpoints) if self.candidates else 0

    def values(self) -> np.ndarray:
        """True values as a ``K x J`` array."""
        return np.array([[p.value for p in c.checkpoints] for c in self.candidates])

    def true_value(self, i: int, j: int) -> float:
        """True value ``v^i_j``."""
        return self.candidates[i].checkpoints[j].value

    def max_iterations(self, budget: int) -> int:
        """Most fine-tuning iterations a budget of ``budget`` transitions allows."""
        return int(budget) // self.finetune_steps

    def check_budget(self, budget: int) -> None:
        """Reject the bank for ``budget`` if it lacks checkpoints.

        Raises
        ------
        BankError
            If the bank has fewer than ``floor(budget / finetune_steps) + 1`` checkpoints.
        BudgetError
            If ``budget`` is not a non-negative integer.
        """
        if not is_int(budget, 0, numpy_ints=True):
            raise BudgetError(f"budget must be a non-negative integer, got {budget!r}")
        need = self.max_iterations(budget) + 1
        if self.n_checkpoints < need:
            raise BankError(
                f"{self.where}: budget {budget} needs {need} checkpoints, "
                f"the bank has {self.n_checkpoints}"
            )

    def oracle(self, budget: int) -> tuple[int, int, float]:
        """``(i*, j*, v*)``: the best policy reachable within ``budget`` (first on ties)."""
        self.check_budget(budget)
        v = self.values()[:, : self.max_iterations(budget) + 1]
        i, j = np.unravel_index(int(np.argmax(v)), v.shape)
        return int(i), int(j), float(v[i, j])

    def oracle_value(self, budget: int) -> float:
        """``v* = max over i and 0 <= j <= floor(budget / finetune_steps)`` of ``v^i_j``."""
        return self.oracle(budget)[2]

    def normalised_score(self, value: float, budget: int) -> float:
        """Score of a selected policy with true value ``value``, as in the paper's tables."""
        oracle = self.oracle_value(budget)
        if not oracle > self.random_value:
            raise BankError(
                f"{self.where}: the normaliser is degenerate for budget {budget}: the oracle "
                f"value {oracle:g} is not above the random value {self.random_value:g}"
            )
        return normalised_score(value, self.random_value, oracle)


def normalised_score(value: float, random_value: float, oracle_value: float) -> float:
    """``100 * (value - random_value) / (oracle_value - random_value)``.

    Raises
    ------
    BankError
        If ``oracle_value`` is not above ``random_value`` (the scale would be
        undefined or inverted).
    """
    if not oracle_value > random_value:
        raise BankError(
            f"the normaliser is degenerate: the oracle value {oracle_value:g} is not above "
            f"the random value {random_value:g}"
        )
    return 100.0 * (value - random_value) / (oracle_value - random_value)

"""A deterministic arena for strategy tests: evaluation returns the true value."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from o2o_select.core.arena import Arena, CandidateInfo, Evaluation
from o2o_select.core.ledger import BudgetLedger


class ScriptedArena(Arena):
    has_oracle = True

    def __init__(
        self,
        values: Sequence[Sequence[float]],
        ope: Sequence[float],
        budget: int,
        behavior_value: float = 0.0,
        finetune_steps: int = 10,
        eval_steps: int = 10,
    ) -> None:
        cands = [CandidateInfo(i, f"c{i}", float(o)) for i, o in enumerate(ope)]
        super().__init__(cands, behavior_value, finetune_steps, eval_steps, BudgetLedger(budget))
        self.values = np.asarray(values, dtype=float)
        self.calls: list[tuple[str, int]] = []
        #: (i, j) -> exploration returns of the iteration that produced pi^i_j
        self.train: dict[tuple[int, int], tuple[float, ...]] = {}

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        return self.train.get((i, j), ())

    def true_value(self, i: int, j: int) -> float:
        return float(self.values[i, j])

    def perform_finetune(self, i: int) -> None:
        self.calls.append(("finetune", i))

    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        self.calls.append(("evaluate", i))
        return Evaluation(i, j, float(self.values[i, j]), 1, steps)

""":class:`BankArena`: an arena that replays a curve bank exactly (the known oracle included)."""

from __future__ import annotations

from typing import Any

import numpy as np

from o2o_select.core.arena import Arena, CandidateInfo, Evaluation
from o2o_select.core.bank.model import CurveBank
from o2o_select.core.errors import BankError
from o2o_select.core.ledger import BudgetLedger


def _probe(actions: Any) -> tuple[float, ...] | None:
    """A candidate's ``probe_actions`` flattened (validated by :func:`validate_bank`)."""
    if actions is None:
        return None
    return tuple(float(x) for row in actions for x in row)


class BankArena(Arena):
    """An :class:`~o2o_select.core.arena.Arena` that replays a curve bank.

    Fine-tuning moves a candidate to its next recorded checkpoint; an
    evaluation of ``pi^i_j`` for ``steps`` transitions draws checkpoint ``j``'s
    episodes in random order without replacement until their lengths reach
    ``steps`` (at least one; all if they run out) and returns their mean.

    Parameters
    ----------
    bank
        The curve bank; it must be long enough for ``ledger.limit``.
    ledger
        The budget ledger (charged by the base class).
    rng
        Generator (or seed) for the evaluation draws.
    """

    has_oracle = True

    def __init__(
        self,
        bank: CurveBank,
        ledger: BudgetLedger,
        rng: np.random.Generator | int,
    ) -> None:
        bank.check_budget(ledger.limit)
        infos = [
            CandidateInfo(
                i, c.name, c.ope, c.algo, dict(c.hparams), _probe(c.extra.get("probe_actions"))
            )
            for i, c in enumerate(bank.candidates)
        ]
        super().__init__(infos, bank.behavior_value, bank.finetune_steps, bank.eval_steps, ledger)
        self.bank = bank
        self.random_value = float(bank.random_value)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._values = bank.values()

    def true_value(self, i: int, j: int) -> float:
        """True value ``v^i_j`` recorded in the bank."""
        return float(self._values[i, j])

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        """The checkpoint's recorded ``train`` block returns (``()`` if none)."""
        tr = self.bank.candidates[i].checkpoints[j].train
        return () if tr is None else tuple(float(x) for x in tr.returns)

    def perform_finetune(self, i: int) -> None:
        nxt = self._checkpoint[i] + 1
        if nxt >= self.bank.n_checkpoints:
            raise BankError(
                f"{self.bank.where}: candidate {i} ({self.candidates[i].name}) checkpoint {nxt}: "
                f"not recorded, the bank has {self.bank.n_checkpoints} checkpoints"
            )

    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        ep = self.bank.candidates[i].checkpoints[j].eval
        order = self.rng.permutation(len(ep))
        reached = np.cumsum(ep.lengths[order])
        # First prefix whose lengths reach ``steps``; all episodes if none does.
        n = min(int(np.searchsorted(reached, steps, side="left")) + 1, len(ep))
        drawn = ep.returns[order[:n]]
        return Evaluation(i, j, float(drawn.mean()), n, steps, float(drawn.std()))

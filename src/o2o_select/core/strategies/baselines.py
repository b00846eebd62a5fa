"""The paper's baselines: OPE, Best (oracle), OE and FT."""

from __future__ import annotations

from typing import ClassVar

from o2o_select.core.arena import Evaluation
from o2o_select.core.errors import BudgetError
from o2o_select.core.strategies.base import Action, Evaluate, FineTune, FineTuned, Outcome, Strategy
from o2o_select.core.strategies.records import EvaluatedStep, FineTunedStep


class OPE(Strategy):
    """Deploy the pretrained policy with the highest OPE estimate; no online work."""

    name: ClassVar[str] = "ope"

    def _start(self) -> None:
        pass

    def ask(self, remaining: int) -> Action | None:
        """Nothing online: the OPE pick needs no budget."""
        return None

    def recommend(self) -> tuple[int, int, float | None]:
        """The pretrained policy with the highest OPE estimate."""
        return self.ope_order()[0], 0, None


class Best(Strategy):
    """Oracle: the pretrained policy with the highest *true* value (an upper bound)."""

    name: ClassVar[str] = "best"
    needs_oracle: ClassVar[bool] = True

    def _start(self) -> None:
        pass

    def ask(self, remaining: int) -> Action | None:
        """Nothing online: the oracle pick needs no budget."""
        return None

    def recommend(self) -> tuple[int, int, float | None]:
        """The pretrained policy with the highest true value (ties: better OPE rank)."""
        oracle = self.p.true_value
        if oracle is None:  # pragma: no cover - start() refuses this
            raise RuntimeError("best without an oracle")
        order = self.ope_order()  # ties go to the better OPE rank
        i = max(order, key=lambda k: (oracle(k, 0), -order.index(k)))
        return i, 0, None


class OE(Strategy):
    """Online evaluation: split the budget evenly over all pretrained policies.

    Each candidate gets ``floor(N / K)`` evaluation transitions (in OPE order);
    the one with the highest estimate is deployed without fine-tuning.
    """

    name: ClassVar[str] = "oe"

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """``K`` transitions: one per candidate."""
        return n_candidates

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return f": it cannot be split over {n_candidates} candidates"

    def _start(self) -> None:
        self.per_candidate = self.p.budget // self.p.n_candidates
        if self.per_candidate < 1:
            raise BudgetError(
                f"budget {self.p.budget} cannot be split over {self.p.n_candidates} candidates"
            )
        self.order = self.ope_order()
        self.next = 0
        self.estimates: dict[int, float] = {}

    def ask(self, remaining: int) -> Action | None:
        """Evaluate the next candidate in OPE order, each once, for ``floor(N / K)`` transitions."""
        if self.next >= len(self.order) or remaining < self.per_candidate:
            return None
        self._remaining = remaining
        return Evaluate(self.order[self.next], self.per_candidate)

    def tell(self, action: Action, outcome: Outcome) -> None:
        """Record the candidate's estimate and move on to the next."""
        if not isinstance(outcome, Evaluation):  # pragma: no cover
            raise TypeError(f"unexpected outcome {outcome!r}")
        self.estimates[outcome.candidate] = outcome.estimate
        self.next += 1
        self.history.append(
            EvaluatedStep(
                candidate=self.p.candidates[outcome.candidate].name,
                index=outcome.candidate,
                checkpoint=outcome.checkpoint,
                estimate=outcome.estimate,
                n_episodes=outcome.n_episodes,
                sd=outcome.sd,
                spent=self.p.budget - (self._remaining - outcome.steps),
            )
        )

    def recommend(self) -> tuple[int, int, float | None]:
        """The evaluated candidate with the highest estimate (ties: better OPE rank)."""
        if not self.estimates:
            return self.order[0], 0, None
        # max over OPE order keeps the better-ranked candidate on ties
        evaluated = [i for i in self.order if i in self.estimates]
        i = max(evaluated, key=lambda k: (self.estimates[k], -evaluated.index(k)))
        return i, 0, self.estimates[i]


class FT(Strategy):
    """Fine-tune the OPE pick with the whole budget; deploy its last checkpoint."""

    name: ClassVar[str] = "ft"

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """One fine-tuning iteration."""
        return finetune_steps

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return f", smaller than one fine-tuning iteration ({finetune_steps} transitions)"

    def _start(self) -> None:
        self.candidate = self.ope_order()[0]
        self.checkpoint = 0

    def ask(self, remaining: int) -> Action | None:
        """Fine-tune the OPE pick once more while an iteration is affordable."""
        if remaining < self.p.finetune_steps:
            return None
        self._remaining = remaining
        return FineTune(self.candidate)

    def tell(self, action: Action, outcome: Outcome) -> None:
        """Record the OPE pick's new checkpoint."""
        if not isinstance(outcome, FineTuned):  # pragma: no cover
            raise TypeError(f"unexpected outcome {outcome!r}")
        self.checkpoint = outcome.checkpoint
        self.history.append(
            FineTunedStep(
                candidate=self.p.candidates[self.candidate].name,
                index=self.candidate,
                checkpoint=outcome.checkpoint,
                spent=self.p.budget - (self._remaining - self.p.finetune_steps),
            )
        )

    def recommend(self) -> tuple[int, int, float | None]:
        """The OPE pick's last checkpoint (no estimate)."""
        return self.candidate, self.checkpoint, None

"""The strategy contract (o2o_select.testing): every registered strategy keeps it, a user's own
strategy can run it, and a broken strategy fails it."""

from __future__ import annotations

import functools
from typing import ClassVar

import numpy as np
import pytest

from o2o_select.core.arena import Evaluation
from o2o_select.core.forecast import Forecaster
from o2o_select.core.strategies import (
    STRATEGIES,
    Action,
    Evaluate,
    EvaluatedStep,
    FineTune,
    FineTunedStep,
    OursConfig,
    Outcome,
    RepairedConfig,
    Strategy,
    make_strategy,
)
from o2o_select.testing import CHECKS, ContractViolation, check_strategy

#: Algorithm 1's forecast with 20 simulations instead of the paper's 100 (the same code path,
#: five times cheaper); every other strategy runs with its defaults.
_FAST = Forecaster(simulations=20)
FAST_SETTINGS = {
    "ours": {"config": OursConfig(forecaster=_FAST)},
    "ours-explore": {"config": OursConfig(forecaster=_FAST)},
    "ours-repaired": {
        "config": RepairedConfig(forecaster=Forecaster(simulations=20, unfittable="legacy"))
    },
}


def registered(name):
    return functools.partial(make_strategy, name, **FAST_SETTINGS.get(name, {}))


# -- every registered strategy ------------------------------------------------------------------
@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_registered_strategy_keeps_the_contract(name, check):
    CHECKS[check](registered(name))


def test_the_contract_has_the_five_checks():
    assert set(CHECKS) == {"budget", "resume", "history", "minimum", "determinism"}


# -- a user's own strategy ----------------------------------------------------------------------
class Toy(Strategy):
    """Evaluate every candidate once in OPE order, then fine-tune the best with the rest."""

    name: ClassVar[str] = "toy"

    @classmethod
    def minimum_budget(cls, finetune_steps, eval_steps, n_candidates):
        return eval_steps  # one evaluation

    def _start(self):
        self.todo = self.ope_order()
        self.best: tuple[float, int] | None = None
        self.checkpoint = 0

    def ask(self, remaining):
        self._remaining = remaining
        if self.todo and remaining >= self.p.eval_steps:
            return Evaluate(self.todo.pop(0))
        if self.best is not None and remaining >= self.p.finetune_steps:
            return FineTune(self.best[1])
        return None

    def tell(self, action, outcome):
        i = outcome.candidate
        if isinstance(outcome, Evaluation):
            if self.best is None or outcome.estimate > self.best[0]:
                self.best = (outcome.estimate, i)
            step = EvaluatedStep(
                self.p.candidates[i].name,
                i,
                outcome.checkpoint,
                outcome.estimate,
                outcome.n_episodes,
                outcome.sd,
                self.p.budget - self._remaining + outcome.steps,
            )
        else:
            self.checkpoint = outcome.checkpoint
            spent = self.p.budget - self._remaining + self.p.finetune_steps
            step = FineTunedStep(self.p.candidates[i].name, i, outcome.checkpoint, spent)
        self.history.append(step)

    def recommend(self):
        if self.best is None:
            return self.ope_order()[0], 0, None
        return self.best[1], self.checkpoint, None


def test_a_users_own_strategy_passes():
    check_strategy(Toy)


def test_check_strategy_refuses_an_unknown_check_name():
    with pytest.raises(ValueError, match="unknown checks"):
        check_strategy(Toy, skip=("budgett",))


# -- broken strategies fail ---------------------------------------------------------------------
class Overspends(Toy):
    """Fine-tunes whatever is left (the ledger refuses the last iteration)."""

    name: ClassVar[str] = "overspends"

    def ask(self, remaining):
        self._remaining = remaining
        if self.todo:
            return Evaluate(self.todo.pop(0))
        return FineTune(0) if remaining > 0 else None


class Unseeded(Toy):
    """Picks whom to fine-tune with randomness of its own, not the run's seed."""

    name: ClassVar[str] = "unseeded"

    def ask(self, remaining):
        self._remaining = remaining
        if remaining < self.p.finetune_steps:
            return None
        return FineTune(int(np.random.default_rng().integers(self.p.n_candidates)))


class Remembers(Toy):
    """Keeps state across runs (a class attribute), so a re-driven run diverges."""

    name: ClassVar[str] = "remembers"
    seen: ClassVar[list[int]] = []

    def ask(self, remaining):
        self._remaining = remaining
        if remaining < self.p.finetune_steps:
            return None
        Remembers.seen.append(1)
        return FineTune(len(Remembers.seen) % self.p.n_candidates)


class Unwritable(Toy):
    """Records its history as bare dictionaries, which do not reload."""

    name: ClassVar[str] = "unwritable"

    def tell(self, action: Action, outcome: Outcome) -> None:
        super().tell(action, outcome)
        self.history[-1] = {"candidate": outcome.candidate}  # type: ignore[call-overload]


class IgnoresMinimum(Toy):
    """Declares a minimum but skips the refusal (its own ``start``)."""

    name: ClassVar[str] = "ignores-minimum"

    def start(self, problem, rng):
        self.problem, self.rng, self.history = problem, rng, []
        self._start()


class BadMinimum(Toy):
    name: ClassVar[str] = "bad-minimum"

    @classmethod
    def minimum_budget(cls, finetune_steps, eval_steps, n_candidates):
        return -1


@pytest.mark.parametrize(
    "broken, check",
    [
        (Overspends, "budget"),
        (Overspends, "minimum"),
        (Unseeded, "determinism"),
        (Unseeded, "resume"),
        (Remembers, "resume"),
        (Remembers, "determinism"),
        (Unwritable, "history"),
        (IgnoresMinimum, "minimum"),
        (IgnoresMinimum, "budget"),
        (BadMinimum, "minimum"),
    ],
)
def test_a_broken_strategy_fails_the_check(broken, check):
    with pytest.raises(ContractViolation, match=rf"^{check}: strategy '{broken.name}'"):
        CHECKS[check](broken)


def test_broken_strategies_pass_the_checks_they_do_not_break():
    # So each failure above is the property it names, not a side effect of the toy.
    check_strategy(Unseeded, skip=("determinism", "resume"))
    check_strategy(Remembers, skip=("resume", "determinism"))
    check_strategy(IgnoresMinimum, skip=("minimum", "budget"))


def test_a_contract_violation_is_an_assertion_error():
    # pytest reports it as a failed test, not as an error in the test.
    assert issubclass(ContractViolation, AssertionError)

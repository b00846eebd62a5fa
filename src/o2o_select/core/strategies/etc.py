"""Explore-then-commit: evaluate a shortlist with part of the budget, then fine-tune the winner."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from o2o_select.core.strategies.base import Action, Evaluate, FineTune, FineTuned, Outcome
from o2o_select.core.strategies.tracked import (
    Tracked,
    _check_count,
    _check_frac,
    _check_nonneg,
    lower_bound,
)


@dataclass(frozen=True)
class ETCConfig:
    """Explore-then-commit settings.

    ``shortlist``: candidates evaluated at ``j = 0``, best OPE first (0 = all K).
    ``explore_fraction``: share of the budget spent on those evaluations, each of
    at least ``eval_steps`` transitions (so a small share evaluates only the best
    OPE candidates of the shortlist).
    ``check_every``: fine-tuning iterations of the winner between greedy
    evaluations (0 = only the final one); between checks the committed candidate is
    tracked by those evaluations only (``etc`` has no ``monitor`` setting).  ``lcb``:
    winner's-curse margin, in standard errors.
    """

    shortlist: int = 0
    explore_fraction: float = 0.25
    check_every: int = 4
    lcb: float = 1.0

    def __post_init__(self) -> None:
        _check_count("shortlist", self.shortlist)
        _check_frac("explore_fraction", self.explore_fraction)
        _check_count("check_every", self.check_every)
        _check_nonneg("lcb", self.lcb)


class ExploreThenCommit(Tracked):
    """Evaluate a shortlist with part of the budget, then fine-tune the winner with the rest."""

    name: ClassVar[str] = "etc"
    config_class: ClassVar[type | None] = ETCConfig
    monitor = "eval"

    def __init__(self, config: ETCConfig | None = None) -> None:
        super().__init__()
        self.config = config or ETCConfig()
        self.lcb = self.config.lcb

    def _start(self) -> None:
        self._reset()
        c = self.config
        self.todo = self.shortlist(c.shortlist)
        explore = int(c.explore_fraction * self.p.budget)
        # Leave room for at least one fine-tuning iteration and the final evaluation.
        explore = min(explore, self.p.budget - self.p.finetune_steps - self.p.eval_steps)
        # Every evaluation gets at least the nominal eval_steps: a shorter one would see a
        # partial episode live (and a whole one in replay, which would flatter the strategy).
        n = min(len(self.todo), max(1, explore // self.p.eval_steps))
        self.todo = self.todo[:n]
        self.per_eval = max(self.p.eval_steps, explore // n)
        self.committed: int | None = None
        self.since_check = 0

    def _phase_label(self) -> str:
        return "explore" if self.committed is None else "commit"

    def _next(self, remaining: int) -> Action | None:
        if self.committed is None:
            if self.todo and remaining - self.per_eval >= self.p.finetune_steps + self.p.eval_steps:
                return Evaluate(self.todo.pop(0), self.per_eval)
            seen = [o for o in self.obs if o.checkpoint == 0]
            order = self.ope_order()
            self.committed = (
                max(
                    seen,
                    key=lambda o: (
                        lower_bound(o.estimate, o.sd, o.n, self.lcb),
                        -order.index(o.candidate),
                    ),
                ).candidate
                if seen
                else order[0]
            )
        i = self.committed
        if remaining < self.p.finetune_steps + self.reserve:
            return None
        c = self.config
        if (
            c.check_every
            and self.since_check >= c.check_every
            and not self._evaluated_now(i)
            and remaining >= self.p.eval_steps + self.p.finetune_steps + self.reserve
        ):
            self.since_check = 0
            return Evaluate(i)
        self.since_check += 1
        return FineTune(i)

    def tell(self, action: Action, outcome: Outcome) -> None:
        """Record an evaluation; a fine-tuning iteration is logged unmonitored (no charge)."""
        if isinstance(outcome, FineTuned):
            # Between checks the committed candidate is not monitored (no charge).
            self.ckpt[outcome.candidate] = outcome.checkpoint
            self._log_step(
                outcome.candidate,
                outcome.checkpoint,
                None,
                self._remaining - self.p.finetune_steps,
                "none",
            )
            return
        super().tell(action, outcome)

    def _final_candidate(self) -> int | None:
        return self.committed


__all__ = ["ETCConfig", "ExploreThenCommit"]

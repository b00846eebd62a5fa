"""Cover-then-commit: evaluate every candidate once, then fine-tune the best; OE when it cannot."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies.base import Action, Evaluate
from o2o_select.core.strategies.baselines import OE
from o2o_select.core.strategies.etc import ETCConfig, ExploreThenCommit
from o2o_select.core.strategies.tracked import Tracked, _check_count, _check_nonneg, lower_bound


@dataclass(frozen=True)
class CoverConfig:
    """Cover-then-commit settings.

    ``shortlist``: candidates covered, best OPE first (0 = all K).
    ``min_commit``: fine-tuning iterations the commit phase must be able to pay
    for (beside the final evaluation) once every covered candidate has had one
    full evaluation; a smaller budget is split evenly over the shortlist, as OE
    does, and nothing is fine-tuned.  ``check_every``: fine-tuning iterations of
    the winner between greedy evaluations (0 = only the final one).  ``lcb``:
    winner's-curse margin, in standard errors.
    """

    shortlist: int = 0
    min_commit: int = 1
    check_every: int = 4
    lcb: float = 1.0

    def __post_init__(self) -> None:
        _check_count("shortlist", self.shortlist)
        if not is_int(self.min_commit, 1):
            raise O2OError(f"min_commit must be an integer >= 1, got {self.min_commit!r}")
        _check_count("check_every", self.check_every)
        _check_nonneg("lcb", self.lcb)


class CoverThenCommit(ExploreThenCommit):
    """Evaluate every candidate once, then fine-tune the best; OE when the budget cannot.

    Where OPE ranks badly (on every suite bank its correlation with the true value
    is negative), an OPE-ranked shortlist or fraction leaves the best candidates
    unseen; covering the pool once costs ``K * eval_steps`` and is what OE buys
    with the whole budget.  This spends the rest, if it pays for ``min_commit``
    iterations and the final evaluation, on the winner (the paper's FT, started
    from OE's pick).
    """

    name: ClassVar[str] = "cover"
    config_class: ClassVar[type | None] = CoverConfig
    monitor = "eval"

    def __init__(self, config: CoverConfig | None = None) -> None:
        Tracked.__init__(self)
        self.cover = config or CoverConfig()
        self.config = ETCConfig(
            shortlist=self.cover.shortlist,
            explore_fraction=1.0,
            check_every=self.cover.check_every,
            lcb=self.cover.lcb,
        )
        self.lcb = self.cover.lcb

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """``K`` transitions: at worst OE's split over the candidates."""
        return n_candidates  # at worst, OE's split

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return OE._minimum_reason(finetune_steps, eval_steps, n_candidates)  # the same split

    def _start(self) -> None:
        self._reset()
        p = self.p
        self.todo = self.shortlist(self.cover.shortlist)
        k = len(self.todo)
        commit = self.cover.min_commit * p.finetune_steps + p.eval_steps
        self.split = p.budget < k * p.eval_steps + commit
        # The split is OE's: floor(N / k) each, shorter than eval_steps when N < k * eval_steps.
        self.per_eval = p.budget // k if self.split else p.eval_steps
        self.committed: int | None = None
        self.since_check = 0

    def _phase_label(self) -> str:
        return "split" if self.split else super()._phase_label()

    def _next(self, remaining: int) -> Action | None:
        if not self.split:
            return super()._next(remaining)
        if self.todo and remaining >= self.per_eval:
            return Evaluate(self.todo.pop(0), self.per_eval)
        seen = [o for o in self.obs if o.checkpoint == 0]
        if seen and self.committed is None:
            self.committed = max(
                seen, key=lambda o: lower_bound(o.estimate, o.sd, o.n, self.lcb)
            ).candidate
        return None


__all__ = ["CoverConfig", "CoverThenCommit"]

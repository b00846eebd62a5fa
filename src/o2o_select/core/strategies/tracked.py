"""The shared frame of etc, cover, halving, rucbe and aops: :class:`Tracked`.

A candidate is *monitored* after each fine-tuning iteration either by an
online evaluation (``"eval"``, as the paper does) or by the exploration
episodes that the iteration completed anyway (``"train"``, the paper's first
open direction; an evaluation is bought when none completed).  A final
evaluation of the policy to deploy is paid from a reserve, and the deployed
policy is the one with the best *lower* confidence bound
``estimate - lcb * sd / sqrt(n)`` among the greedy evaluations (winner's-curse
control: the max of noisy estimates is biased upward, more so for the noisier
ones).  The strategies on it are one module each:
:mod:`~o2o_select.core.strategies.etc`, :mod:`~o2o_select.core.strategies.cover`,
:mod:`~o2o_select.core.strategies.halving`, :mod:`~o2o_select.core.strategies.rucbe`
and :mod:`~o2o_select.core.strategies.aops`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from o2o_select.core.arena import Evaluation
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies.base import Action, Evaluate, FineTuned, Outcome, Strategy
from o2o_select.core.strategies.records import TrackedStep

MONITORS = ("eval", "train")


def _check_monitor(m: str) -> None:
    if m not in MONITORS:
        raise O2OError(f"monitor must be 'eval' or 'train', got {m!r}")


def _check_frac(name: str, v: float, lo_open: bool = True) -> None:
    ok = (
        isinstance(v, int | float)
        and not isinstance(v, bool)
        and math.isfinite(v)
        and (0 < v <= 1 if lo_open else 0 <= v <= 1)
    )
    if not ok:
        raise O2OError(f"{name} must be in {'(0, 1]' if lo_open else '[0, 1]'}, got {v!r}")


def _check_nonneg(name: str, v: float) -> None:
    if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
        raise O2OError(f"{name} must be a finite number >= 0, got {v!r}")


def _check_count(name: str, v: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise O2OError(f"{name} must be an integer >= 0, got {v!r}")


def lower_bound(estimate: float, sd: float | None, n: int, kappa: float) -> float:
    """``estimate - kappa * sd / sqrt(n)``: the score a deployment choice ranks by."""
    if kappa == 0 or sd is None or n < 1:
        return estimate
    return estimate - kappa * sd / math.sqrt(n)


def recent_mean(xs: list[float], window: float) -> float:
    """Mean of the last ``ceil(window * len(xs))`` values (RSR's recent-window estimator)."""
    h = max(1, math.ceil(window * len(xs)))
    return float(np.mean(xs[-h:]))


@dataclass(frozen=True)
class _Obs:
    candidate: int
    checkpoint: int
    estimate: float
    n: int
    sd: float | None
    source: str  # "eval" (greedy evaluation) or "train" (exploration episodes)


class Tracked(Strategy):
    """Shared frame: monitoring, the observation log, the final evaluation and the LCB pick."""

    #: Transitions kept back for the final evaluation of the policy to deploy.
    monitor: str = "eval"
    lcb: float = 1.0

    def _reset(self) -> None:
        self.obs: list[_Obs] = []
        self.series: dict[int, list[float]] = {}
        self.ckpt = [0] * self.p.n_candidates
        self._pending_eval: int | None = None
        self._remaining = self.p.budget
        self._final_done = False

    # -- accounting -----------------------------------------------------------
    @property
    def reserve(self) -> int:
        """Budget kept for the final greedy evaluation."""
        return self.p.eval_steps

    def iteration_cost(self) -> int:
        """Worst-case cost of one monitored fine-tuning iteration."""
        return self.p.finetune_steps + (self.p.eval_steps if self.monitor == "eval" else 0)

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """Smallest budget the strategy can work with: one iteration plus the final evaluation."""
        return finetune_steps + eval_steps

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return (
            f" (one fine-tuning iteration of {finetune_steps} plus an evaluation of {eval_steps})"
        )

    # -- ask/tell plumbing ------------------------------------------------------
    def ask(self, remaining: int) -> Action | None:
        """A pending evaluation if affordable, else the next step, else the final evaluation."""
        self._remaining = remaining
        if self._pending_eval is not None:
            pending = self._pending_eval
            if remaining >= self.p.eval_steps:
                return Evaluate(pending)
            # No longer affordable (a killed attempt's charge stays spent):
            # the checkpoint goes unmonitored.
            self._pending_eval = None
            self._log_step(pending, self.ckpt[pending], None, remaining, "none")
        act = self._next(remaining)
        if act is not None:
            return act
        if not self._final_done:
            self._final_done = True
            i = self._final_candidate()
            if i is not None and remaining >= self.p.eval_steps and not self._evaluated_now(i):
                return Evaluate(i)
        return None

    def tell(self, action: Action, outcome: Outcome) -> None:
        """Record an evaluation; after fine-tuning, exploration returns or a pending evaluation."""
        if isinstance(outcome, FineTuned):
            i = outcome.candidate
            self.ckpt[i] = outcome.checkpoint
            left = self._remaining - self.p.finetune_steps
            if self.monitor == "train" and outcome.train_returns:
                r = outcome.train_returns
                self._record(
                    _Obs(
                        i, outcome.checkpoint, float(np.mean(r)), len(r), float(np.std(r)), "train"
                    ),
                    left,
                )
            elif left >= self.p.eval_steps:
                self._pending_eval = i
            else:
                self._log_step(i, outcome.checkpoint, None, left, "none")
            return
        if not isinstance(outcome, Evaluation):  # pragma: no cover
            raise TypeError(f"unexpected outcome {outcome!r}")
        self._pending_eval = None
        self._record(
            _Obs(
                outcome.candidate,
                outcome.checkpoint,
                outcome.estimate,
                outcome.n_episodes,
                outcome.sd,
                "eval",
            ),
            self._remaining - outcome.steps,
        )

    def _record(self, ob: _Obs, left: int) -> None:
        self.obs.append(ob)
        self.series.setdefault(ob.candidate, []).append(ob.estimate)
        self._observed(ob)
        self._log_step(ob.candidate, ob.checkpoint, ob, left, ob.source)

    def _log_step(self, i: int, j: int, ob: _Obs | None, left: int, source: str) -> None:
        self.history.append(
            TrackedStep(
                iteration=len(self.history) + 1,
                candidate=self.p.candidates[i].name,
                index=i,
                checkpoint=j,
                estimate=None if ob is None else ob.estimate,
                n_episodes=0 if ob is None else ob.n,
                sd=None if ob is None else ob.sd,
                source=source,
                phase=self._phase_label(),
                spent=self.p.budget - left,
            )
        )

    def _evaluated_now(self, i: int) -> bool:
        return any(
            o.candidate == i and o.checkpoint == self.ckpt[i] and o.source == "eval"
            for o in self.obs
        )

    # -- hooks for the subclasses -------------------------------------------------
    def _next(self, remaining: int) -> Action | None:
        raise NotImplementedError

    def _observed(self, ob: _Obs) -> None:  # noqa: B027 - optional hook
        pass

    def _final_candidate(self) -> int | None:
        raise NotImplementedError

    def _phase_label(self) -> str:
        return ""

    # -- the pick ------------------------------------------------------------------------
    def recommend(self) -> tuple[int, int, float | None]:
        """The greedy evaluation with the best lower bound, else the final candidate's policy."""
        greedy = [o for o in self.obs if o.source == "eval"]
        if greedy:
            best = max(
                range(len(greedy)),
                key=lambda k: (
                    lower_bound(greedy[k].estimate, greedy[k].sd, greedy[k].n, self.lcb),
                    -k,
                ),
            )
            o = greedy[best]
            return o.candidate, o.checkpoint, o.estimate
        i = self._final_candidate()
        if i is None:
            i = self.ope_order()[0]
        last = [o for o in self.obs if o.candidate == i and o.checkpoint == self.ckpt[i]]
        return i, self.ckpt[i], (last[-1].estimate if last else None)

    def shortlist(self, m: int) -> list[int]:
        """The ``m`` best candidates by OPE (all if ``m`` is 0 or exceeds K)."""
        order = self.ope_order()
        return order if m <= 0 else order[: min(m, len(order))]


__all__ = ["MONITORS", "Tracked", "lower_bound", "recent_mean"]

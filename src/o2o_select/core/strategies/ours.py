"""Algorithm 1: adaptive policy selection and fine-tuning by max-UCB."""

from __future__ import annotations

import heapq
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from o2o_select.core.arena import Evaluation
from o2o_select.core.errors import ForecastFallbackWarning, O2OError
from o2o_select.core.forecast import Forecaster
from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.core.strategies.base import Action, Evaluate, FineTune, FineTuned, Outcome, Strategy
from o2o_select.core.strategies.records import OursStep


@dataclass(frozen=True)
class OursConfig:
    """Constants of Algorithm 1, with the paper's values as defaults.

    ``pseudo_observations`` is ``t̲`` (paper: 5); the forecaster carries ``R``
    (100 simulations) and the 95th percentile.
    """

    pseudo_observations: int = ForecastSettings.pseudo_observations
    forecaster: Forecaster = field(default_factory=Forecaster)
    #: ``"eval"``: the paper -- every fine-tuning iteration is followed by an
    #: online evaluation.  ``"train"``: beyond the paper (its first open
    #: direction) -- the estimate is the mean return of the exploration
    #: episodes completed *during* fine-tuning, which cost nothing extra; an
    #: evaluation is bought only when no episode completed.
    monitor: str = "eval"

    def __post_init__(self) -> None:
        if self.pseudo_observations < 1:
            raise O2OError(f"pseudo_observations must be >= 1, got {self.pseudo_observations}")
        if self.monitor not in ("eval", "train"):
            raise O2OError(f"monitor must be 'eval' or 'train', got {self.monitor!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "pseudo_observations": self.pseudo_observations,
            "forecaster": self.forecaster.to_dict(),
            "monitor": self.monitor,
        }


def queue_key(max_ucb: float, rank: int, ope_rank: int) -> tuple[float, int, int]:
    """Heap key of Algorithm 1: larger max-UCB first, then smaller rank.

    ``rank`` is the candidate's OPE rank (1 = best) while it is pretrained and
    0 once fine-tuned, so a fine-tuned policy beats a pretrained one at equal
    max-UCB.  Ties among fine-tuned policies (both rank 0), which the paper
    leaves open, go to the better OPE rank.
    """
    return (-max_ucb, rank, ope_rank)


class Ours(Strategy):
    """Adaptive selection and fine-tuning (the paper's Algorithm 1).

    Each iteration pops the candidate with the largest max-UCB, fine-tunes it
    one iteration, evaluates it, appends the estimate to its value series,
    refits the forecaster and pushes it back with its new max-UCB over the
    iterations that the remaining budget still allows.  Returns the policy in
    ``Π`` with the best estimated value.
    """

    name: ClassVar[str] = "ours"
    takes_forecast_config: ClassVar[bool] = True

    def __init__(self, config: OursConfig | None = None) -> None:
        super().__init__()
        self.config = config or OursConfig()

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        return finetune_steps + eval_steps

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return (
            f", smaller than one iteration ({finetune_steps} fine-tuning + {eval_steps} "
            "evaluation transitions)"
        )

    def _start(self) -> None:
        p = self.p
        self.monitor = self.config.monitor
        self.iteration_cost = p.finetune_steps + (p.eval_steps if self.monitor == "eval" else 0)
        self.ranks = self.ope_ranks()
        priors = self._priors()
        self.series: list[list[float]] = [
            [priors[i]] * self.config.pseudo_observations for i in range(p.n_candidates)
        ]
        self.heap: list[tuple[tuple[float, int, int], int]] = [
            (queue_key(priors[i], self.ranks[i], self.ranks[i]), i) for i in range(p.n_candidates)
        ]
        heapq.heapify(self.heap)
        self.policies: list[tuple[float, int, int]] = []  # Π: (estimate, candidate, checkpoint)
        self._current: int | None = None
        self._awaiting_eval = False
        self._remaining_at_pop = 0
        self._remaining_at_eval = 0
        self._checkpoint_of = [0] * p.n_candidates

    def ask(self, remaining: int) -> Action | None:
        if self._awaiting_eval:
            if self._current is None:  # pragma: no cover - internal invariant
                raise RuntimeError("evaluation pending without a current candidate")
            if remaining >= self.p.eval_steps:
                self._remaining_at_eval = remaining
                return Evaluate(self._current)
            # The evaluation is no longer affordable (an attempt was killed and
            # its charge stays spent): the checkpoint goes without an estimate.
            self._awaiting_eval = False
            i = self._current
            self._observe(i, self._checkpoint_of[i], None, 0, remaining, "none")
        if remaining < self.iteration_cost or not self.heap:
            return None
        _, i = heapq.heappop(self.heap)
        self._current = i
        self._remaining_at_pop = remaining
        return FineTune(i)

    def tell(self, action: Action, outcome: Outcome) -> None:
        if isinstance(outcome, FineTuned):
            self._checkpoint_of[outcome.candidate] = outcome.checkpoint
            after_ft = self._remaining_at_pop - self.p.finetune_steps
            if self.monitor == "eval":
                self._awaiting_eval = True
            elif outcome.train_returns:
                est = float(np.mean(outcome.train_returns))
                self._observe(
                    outcome.candidate,
                    outcome.checkpoint,
                    est,
                    len(outcome.train_returns),
                    after_ft,
                    "train",
                    float(np.std(outcome.train_returns)),
                )
            elif after_ft >= self.p.eval_steps:
                self._awaiting_eval = True  # no exploration episode completed: buy an evaluation
            else:
                self._observe(outcome.candidate, outcome.checkpoint, None, 0, after_ft, "none")
            return
        if not isinstance(outcome, Evaluation):  # pragma: no cover
            raise TypeError(f"unexpected outcome {outcome!r}")
        self._awaiting_eval = False
        # What is left after this evaluation, counted from the budget seen when
        # it was asked (a killed earlier attempt's charge stays spent).
        self._observe(
            outcome.candidate,
            outcome.checkpoint,
            outcome.estimate,
            outcome.n_episodes,
            self._remaining_at_eval - outcome.steps,
            "eval",
            outcome.sd,
        )

    def _observe(
        self,
        i: int,
        j: int,
        estimate: float | None,
        n_episodes: int,
        remaining_after: int,
        source: str,
        sd: float | None = None,
    ) -> None:
        """Record ``pi^i_j``'s estimate, refit, and push it back (Algorithm 1, lines 10-17)."""
        if estimate is None:
            # Nothing observed and nothing affordable: keep its series and old priority.
            prev = next(
                (
                    e.max_ucb
                    for e in reversed(self.history)
                    if isinstance(e, OursStep) and e.index == i and e.max_ucb is not None
                ),
                self.p.behavior_value,
            )
            heapq.heappush(self.heap, (queue_key(prev, 0, self.ranks[i]), i))
            self._log(i, j, None, 0, None, [], "no estimate", remaining_after, source)
            return
        self.policies.append((estimate, i, j))
        self.series[i].append(estimate)
        horizon = remaining_after // self.iteration_cost
        ucb: list[float] = []
        m_ucb: float | None = None
        fallback: str | None = None
        if horizon >= 1:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ForecastFallbackWarning)
                fc = self.config.forecaster.ucb(np.asarray(self.series[i]), horizon, self.rng)
            for w in caught:  # re-emit anything that is not ours to record
                if not issubclass(w.category, ForecastFallbackWarning):
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            ucb, m_ucb, fallback = [float(x) for x in fc.ucb], fc.max_ucb, fc.fallback
            ucb, m_ucb = self._bound(ucb, m_ucb)
            heapq.heappush(self.heap, (queue_key(m_ucb, 0, self.ranks[i]), i))
        self._log(i, j, estimate, n_episodes, m_ucb, ucb, fallback, remaining_after, source, sd)

    def _priors(self) -> list[float]:
        """Pseudo-observations and initial heap values: ``v_B`` for every candidate (the paper)."""
        return [self.p.behavior_value] * self.p.n_candidates

    def _bound(self, ucb: list[float], m_ucb: float) -> tuple[list[float], float]:
        """The forecast's UCB path and max-UCB, unchanged (the paper); a hook for variants."""
        return ucb, m_ucb

    def _log(
        self,
        i: int,
        j: int,
        estimate: float | None,
        n_episodes: int,
        m_ucb: float | None,
        ucb: list[float],
        fallback: str | None,
        remaining_after: int,
        source: str,
        sd: float | None = None,
    ) -> None:
        self.history.append(
            OursStep(
                iteration=len(self.history) + 1,
                candidate=self.p.candidates[i].name,
                index=i,
                checkpoint=j,
                estimate=estimate,
                n_episodes=n_episodes,
                sd=sd,
                source=source,
                max_ucb=m_ucb,
                ucb=tuple(ucb),
                fallback=fallback,
                queue=tuple(self.p.candidates[k].name for _, k in sorted(self.heap)),
                spent=self.p.budget - remaining_after,
            )
        )

    def recommend(self) -> tuple[int, int, float | None]:
        if not self.policies:
            # Budget below one iteration: nothing in Π; deploy the OPE pick.
            return self.ope_order()[0], 0, None
        best = max(range(len(self.policies)), key=lambda k: (self.policies[k][0], -k))
        est, i, j = self.policies[best]
        return i, j, est


class OursExplore(Ours):
    """Algorithm 1 monitored by exploration rollouts (``monitor="train"``).

    The paper's first open direction: each iteration costs only the
    fine-tuning transitions; the value estimate is the mean return of the
    exploration episodes completed during fine-tuning.
    """

    name: ClassVar[str] = "ours-explore"

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        return finetune_steps

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return f", smaller than one fine-tuning iteration ({finetune_steps} transitions)"

    def __init__(self, config: OursConfig | None = None) -> None:
        base = config or OursConfig()
        super().__init__(OursConfig(base.pseudo_observations, base.forecaster, monitor="train"))


@dataclass(frozen=True)
class RepairedConfig:
    """Algorithm 1 with the repairs the real banks call for (each can be switched off).

    ``prior_scale``: untried candidates start at ``v_B + prior_scale * z_i * s``
    instead of ``v_B`` for all, with ``z_i`` the candidate's standardised OPE
    score and ``s = |v_B - random_value|`` (so the OPE ranking shapes the queue,
    not only its ties); 0 is the paper's ``v_B``.  ``clip``: UCBs are capped at
    ``best + clip * s``, ``best`` the highest estimate (or prior) so far, so a
    noisy first jump cannot make a max-UCB far above any attainable return;
    ``None`` disables the cap.  ``monitor``: ``"eval"`` (the paper) or
    ``"train"`` (exploration episodes, as ``ours-explore``).
    """

    pseudo_observations: int = 1
    prior_scale: float = 0.5
    clip: float | None = 0.25
    monitor: str = "eval"
    forecaster: Forecaster = field(default_factory=Forecaster)

    def __post_init__(self) -> None:
        OursConfig(self.pseudo_observations, self.forecaster, self.monitor)  # same checks
        for name in ("prior_scale", "clip"):
            v = getattr(self, name)
            if v is None and name == "clip":
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
                raise O2OError(f"{name} must be a finite number >= 0, got {v!r}")


class OursRepaired(Ours):
    """Algorithm 1 with OPE-shaped priors and UCBs capped to an attainable range."""

    name: ClassVar[str] = "ours-repaired"
    config_class: ClassVar[type | None] = RepairedConfig
    takes_forecast_config: ClassVar[bool] = False  # its own RepairedConfig

    def __init__(self, config: RepairedConfig | None = None) -> None:
        self.repair = config or RepairedConfig()
        r = self.repair
        super().__init__(OursConfig(r.pseudo_observations, r.forecaster, monitor=r.monitor))

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        return finetune_steps + eval_steps

    def _scale(self) -> float:
        rv = self.p.random_value
        s = abs(self.p.behavior_value - rv) if rv is not None else abs(self.p.behavior_value)
        return s if s > 0 else 1.0

    def _priors(self) -> list[float]:
        ope = np.array([c.ope for c in self.p.candidates], dtype=float)
        sd = float(ope.std())
        z = (ope - ope.mean()) / sd if sd > 0 else np.zeros_like(ope)
        return [
            float(self.p.behavior_value + self.repair.prior_scale * zi * self._scale()) for zi in z
        ]

    def _bound(self, ucb: list[float], m_ucb: float) -> tuple[list[float], float]:
        if self.repair.clip is None:
            return ucb, m_ucb
        seen = [e for e, _, _ in self.policies] + [self.p.behavior_value]
        cap = max(seen) + self.repair.clip * self._scale()
        ucb = [min(u, cap) for u in ucb]
        return ucb, min(m_ucb, cap)


__all__ = ["Ours", "OursConfig", "OursExplore", "OursRepaired", "RepairedConfig", "queue_key"]

"""Algorithm 1: adaptive policy selection and fine-tuning by max-UCB.

The offline stage (lines 1-3: ``v_B``, the ``K`` candidates and their OPE
estimates) is :mod:`o2o_select.experiments.offline`; a strategy receives its
results as a :class:`~o2o_select.core.strategies.base.Problem`.  This module is
the rest of Algorithm 1 [1]_, line by line:

* lines 4-7 (OPE ranks ``r^i``, value lists of ``t̲`` pseudo-observations
  ``v_B``, the heap of ``(pi^i_0, v_B, r^i)``, ``Π = {}``): :meth:`Ours._start`,
  with the heap order of :func:`queue_key`;
* lines 8-11 (loop, pop, fine-tune, evaluate): :meth:`Ours.ask` and
  :meth:`Ours.tell`, one action at a time, while the budget pays for an
  iteration;
* lines 12-19 (append to ``Π`` and ``v^i``, fit AR(2)-ARCH(1), ``τ``, simulate,
  UCB, max-UCB, push with rank 0): :meth:`Ours._observe`, the forecast being
  :meth:`~o2o_select.core.forecast.Forecaster.ucb`;
* lines 20-21 (``π* = max Π``): :meth:`Ours.recommend`.

What the paper leaves open, and what this module chooses.  Algorithm 1 and
its forecasting paragraphs fix ``t̲ = 5``, ``R = 100``, the 95th percentile
and AR(2)-ARCH(1) fitted with ``arch``; those constants are kept.  They do not
say:

1. *What gives the UCB where the model cannot be fitted.*  Line 14 fits
   AR(2)-ARCH(1) after every iteration, but ``arch`` refuses 5 parameters on
   a series of ``t̲ + 1 = 6`` points (AR(2) leaves 4 usable observations), so
   on each candidate's first iteration the paper's model does not exist.
   This is the declared setting ``unfittable``
   (:class:`~o2o_select.core.forecast_settings.ForecastSettings`; ``[online.forecast]
   unfittable``, ``--unfittable``; the modes are defined in
   :mod:`o2o_select.core.forecast`).  Chosen on principle, before any bank
   was replayed with it: ``"last"``, the UCB is the first estimate itself.
   One real estimate says nothing about the candidate's own variability (the
   pseudo-observations are a point prior at ``v_B`` with no spread, so their
   jump to the first estimate is not a step of the series), so there is no
   spread to add; and it gives the behaviour the paper describes -- "if a
   selected policy is not improving, other candidate policies are
   selected": a candidate whose first estimate falls below ``v_B`` ranks
   below every untried candidate (queued at ``v_B``) and gives way to them,
   while one that beats ``v_B`` keeps the pick.  The two other principled
   readings decide the same at ``t̲ = 5``: ``"random-walk"`` (spread from real
   differences only: none yet, so 0) and ``"ladder"`` (the largest smaller
   model of the family ``arch`` can fit: every AR(p) regressor is then the
   constant ``v_B``, collinear with the intercept, so none is identified).
   The bound used before this setting existed -- a random walk whose spread
   includes the pseudo-observation jump, which ranks a first estimate far
   below ``v_B`` *above* ``v_B`` and keeps it -- stays available as
   ``"legacy"``.
2. *Whether a fit of an unidentified model counts.*  At a candidate's second
   iteration (7 points) ``arch`` accepts AR(2)-ARCH(1), but the second lag
   of every usable observation is ``v_B``, so the AR(2) mean is not
   identified; its QML fit is one of a line of equally good fits.  Line 14 is
   taken literally: the fit is used.  From the third iteration on the model
   is identified.
3. *How the series is scaled for the fit.*  The model is affine-equivariant,
   but ``arch``'s optimiser is well conditioned only near unit scale, so the
   series is standardised (``standardize = true``) and the simulated paths
   mapped back; ``--raw-series`` fits the raw values (where the fit is not
   identified, item 2, the two differ).
4. *What happens when a fit fails, does not converge or is explosive* (AR
   spectral radius above ``max_root = 1``): the random walk ``v_last + z_q s
   sqrt(h)`` with ``s`` from the differences of real estimates only
   (``legacy``: all differences).
5. *Ties*: in the heap among fine-tuned policies, the better OPE rank
   (:func:`queue_key`); in ``π* = max Π``, the earlier entry.
6. *The horizon*: the budget is counted in transitions; ``τ`` is the
   iterations the remaining budget still pays for, and a candidate with none
   is not re-queued.

Each step's history says which model produced its UCB (``model``: the
paper's ``ar2-arch1``, ``"last"``, ``"random-walk"`` or a smaller model) and
why the paper's did not (``fallback``).  Every mode, measured on the
committed real banks with each ranking of the pool, with the rate at which
the paper's model produced the UCB per iteration:
``benchmarks/results/first-fits/`` (``benchmarks/first_fits.sh``).

References
----------
.. [1] A. K. Bozkurt, X. Xu, S. Zhang, M. Pajic and Y. Motai, "Adaptive Policy
   Selection and Fine-Tuning under Interaction Budgets for Offline-to-Online
   Reinforcement Learning", L4DC 2026 (``../shared/paper.tex``), Section 3,
   Algorithm 1.
"""

from __future__ import annotations

import heapq
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from o2o_select.core.arena import Evaluation
from o2o_select.core.configio import CODE_ONLY
from o2o_select.core.errors import ForecastFallbackWarning, O2OError
from o2o_select.core.forecast import Forecaster
from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.core.strategies.base import Action, Evaluate, FineTune, FineTuned, Outcome, Strategy
from o2o_select.core.strategies.records import OursStep


@dataclass(frozen=True)
class OursConfig:
    """Constants of Algorithm 1, with the paper's values as defaults.

    ``pseudo_observations`` is ``t̲`` (paper: 5; Algorithm 1, line 5); the
    forecaster (lines 14-18) carries ``R`` (100 simulations) and the 95th
    percentile.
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
        """The settings as a plain dict (the forecaster's as its own ``to_dict``)."""
        return {
            "pseudo_observations": self.pseudo_observations,
            "forecaster": self.forecaster.to_dict(),
            "monitor": self.monitor,
        }


def queue_key(max_ucb: float, rank: int, ope_rank: int) -> tuple[float, int, int]:
    """Heap key of Algorithm 1 (lines 6 and 19): larger max-UCB first, then smaller rank.

    ``rank`` is the candidate's OPE rank (1 = best) while it is pretrained and
    0 once fine-tuned, so a fine-tuned policy beats a pretrained one at equal
    max-UCB.  Ties among fine-tuned policies (both rank 0), which the paper
    leaves open, go to the better OPE rank.
    """
    return (-max_ucb, rank, ope_rank)


class Ours(Strategy):
    """Adaptive selection and fine-tuning (the paper's Algorithm 1, lines 4-21).

    Each iteration pops the candidate with the largest max-UCB (line 9),
    fine-tunes it one iteration (line 10), evaluates it (line 11), appends the
    estimate to ``Π`` and to its value series (lines 12-13), refits the
    forecaster (line 14) and pushes it back (line 19) with its new max-UCB
    (lines 16-18) over the iterations that the remaining budget still allows
    (line 15).  Returns the policy in ``Π`` with the best estimated value
    (lines 20-21).  The budget ``N`` is counted in transitions, not
    iterations: the loop (line 8) runs while one more iteration is affordable.
    """

    name: ClassVar[str] = "ours"
    takes_forecast_config: ClassVar[bool] = True

    def __init__(self, config: OursConfig | None = None) -> None:
        super().__init__()
        self.config = config or OursConfig()

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """One iteration: fine-tuning plus evaluation transitions."""
        return finetune_steps + eval_steps

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return (
            f", smaller than one iteration ({finetune_steps} fine-tuning + {eval_steps} "
            "evaluation transitions)"
        )

    def _start(self) -> None:
        """Ranks, value lists, heap and ``Π`` (Algorithm 1, lines 4-7)."""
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
        """Evaluate the candidate just fine-tuned, else pop the heap's best and fine-tune it.

        Algorithm 1, lines 8-11: the loop runs while ``remaining`` pays for one
        more iteration (line 8), pops the largest max-UCB (line 9), asks for one
        fine-tuning iteration (line 10) and then for its evaluation (line 11).
        """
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
        """Record a new checkpoint and await its evaluation; observe an evaluation's estimate.

        After fine-tuning (Algorithm 1, line 10) the checkpoint waits for its
        evaluation (line 11); with ``monitor="train"`` the exploration returns
        are the estimate instead.  An estimate goes to :meth:`_observe`
        (lines 12-19).
        """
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
        """Record ``pi^i_j``'s estimate, refit, and push it back (Algorithm 1, lines 12-19).

        Appends the estimate to ``Π`` (line 12) and to ``v^i`` (line 13); the
        horizon ``|τ|`` (line 15) is the number of iterations that
        ``remaining_after`` still pays for; the forecaster fits, simulates and
        takes the UCB path and its maximum (lines 14, 16-18), and the candidate
        goes back on the heap with rank 0 (line 19).  With no iteration left
        (``|τ| = 0``) nothing is forecast and the candidate is not pushed back.
        A checkpoint without an estimate appends nothing and goes back with the
        candidate's last max-UCB (``v_B`` if it has none).
        """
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
        model: str | None = None
        if horizon >= 1:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ForecastFallbackWarning)
                fc = self.config.forecaster.ucb(
                    np.asarray(self.series[i]),
                    horizon,
                    self.rng,
                    pseudo=self.config.pseudo_observations,
                )
            for w in caught:  # re-emit anything that is not ours to record
                if not issubclass(w.category, ForecastFallbackWarning):
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            ucb, m_ucb, fallback = [float(x) for x in fc.ucb], fc.max_ucb, fc.fallback
            model = fc.model or None
            ucb, m_ucb = self._bound(ucb, m_ucb)
            heapq.heappush(self.heap, (queue_key(m_ucb, 0, self.ranks[i]), i))
        self._log(
            i, j, estimate, n_episodes, m_ucb, ucb, fallback, remaining_after, source, sd, model
        )

    def _priors(self) -> list[float]:
        """Pseudo-observations and initial heap values: ``v_B`` for each (the paper; lines 5-6)."""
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
        model: str | None = None,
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
                model=model,
                queue=tuple(self.p.candidates[k].name for _, k in sorted(self.heap)),
                spent=self.p.budget - remaining_after,
            )
        )

    def recommend(self) -> tuple[int, int, float | None]:
        """The policy in ``Π`` with the best estimate; the OPE pick if ``Π`` is empty.

        Algorithm 1, lines 20-21 (ties go to the earlier entry of ``Π``).
        """
        if not self.policies:
            # Nothing in Π: start() refuses a budget below one iteration, so only a run
            # stopped before its first evaluation gets here; deploy the OPE pick.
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
        """One fine-tuning iteration (monitoring by exploration episodes costs nothing)."""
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
    #: The forecast as this variant was cross-validated with: the ``legacy`` bound
    #: where the model is unfittable (with one pseudo-observation, the first six
    #: iterations), which its cap exists to tame.  Set in Python only (an object, not a
    #: ``[strategy.ours-repaired]`` key).
    forecaster: Forecaster = field(
        default_factory=lambda: Forecaster(unfittable="legacy"), metadata=CODE_ONLY
    )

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
        """One iteration: fine-tuning plus evaluation transitions."""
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

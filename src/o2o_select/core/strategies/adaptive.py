"""Strategies beyond Algorithm 1: explore-then-commit, successive halving, a rising-bandit index.

All three share one frame (:class:`Tracked`): a candidate is *monitored*
after each fine-tuning iteration either by an online evaluation (``"eval"``,
as the paper does) or by the exploration episodes that the iteration
completed anyway (``"train"``, the paper's first open direction; an
evaluation is bought when none completed).  A final evaluation of the policy
to deploy is paid from a reserve, and the deployed policy is the one with the
best *lower* confidence bound ``estimate - lcb * sd / sqrt(n)`` among the
greedy evaluations (winner's-curse control: the max of noisy estimates is
biased upward, more so for the noisier ones).  Successive halving follows
[2]_ and the rising-bandit index is R-UCBE [1]_.

References
----------
.. [1] M. Mussi, A. Montenegro, F. Trovò, M. Restelli and A. M. Metelli, "Best Arm
   Identification for Stochastic Rising Bandits", ICML 2024 (R-SR, R-UCBE).
.. [2] Z. Karnin, T. Koren and O. Somekh, "Almost Optimal Exploration in Multi-Armed
   Bandits", ICML 2013 (successive halving).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from o2o_select.core.arena import Evaluation
from o2o_select.core.checks import is_int
from o2o_select.core.errors import BudgetError, O2OError
from o2o_select.core.strategies.base import Action, Evaluate, FineTune, FineTuned, Outcome, Strategy
from o2o_select.core.strategies.baselines import OE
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


def rucbe_index(xs: list[float], future: int, window: float, sigma: float, a: float) -> float:
    """Optimistic index of a rested rising arm (R-UCBE, Mussi et al. 2024, eq. of Sec. 5).

    With ``n`` observations ``x_1..x_n`` and ``h = max(1, floor(window * n))``::

        mu = (1/h) sum_{l=n-h+1}^{n} [ x_l + (t - l) (x_l - x_{l-h}) / h ]
        beta = sigma (t - n + h - 1) sqrt(a / h^3)

    where ``t = n + future`` is the arm's pull count if it got every pull
    still affordable.  Needs ``n >= 2h``; fewer observations give ``+inf``
    (the arm must be tried first).
    """
    n = len(xs)
    h = max(1, math.floor(window * n))
    if n < 2 * h:
        return math.inf
    t = n + future
    x = np.asarray(xs, dtype=float)
    ls = np.arange(n - h + 1, n + 1)  # 1-based l
    slope = (x[ls - 1] - x[ls - h - 1]) / h
    mu = float(np.mean(x[ls - 1] + (t - ls) * slope))
    beta = sigma * (t - n + h - 1) * math.sqrt(a / h**3)
    return mu + beta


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

    def _check_budget(self) -> None:
        msg = self.budget_shortfall(
            self.p.budget, self.p.finetune_steps, self.p.eval_steps, self.p.n_candidates
        )
        if msg is not None:
            raise BudgetError(msg)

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


# -- explore-then-commit ---------------------------------------------------------------------
@dataclass(frozen=True)
class ETCConfig:
    """Explore-then-commit settings.

    ``shortlist``: candidates evaluated at ``j = 0``, best OPE first (0 = all K).
    ``explore_fraction``: share of the budget spent on those evaluations, each of
    at least ``eval_steps`` transitions (so a small share evaluates only the best
    OPE candidates of the shortlist).
    ``check_every``: fine-tuning iterations of the winner between greedy
    evaluations (0 = only the final one).  ``monitor``: how the committed
    candidate is tracked between checks.  ``lcb``: winner's-curse margin, in
    standard errors.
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
        self._check_budget()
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


# -- cover-then-commit -----------------------------------------------------------------------------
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
        self._check_budget()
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


# -- successive halving (rising successive rejects) ---------------------------------------------
@dataclass(frozen=True)
class HalvingConfig:
    """Successive-halving settings (Rising Successive Rejects with halving phases).

    ``shortlist`` candidates (best OPE first; 0 = all) are fine-tuned equally
    in phases; after each phase the survivors are ranked by the mean of the
    last ``window`` fraction of their observations and the best ``keep``
    fraction survive, until one is left, which gets the rest of the budget.
    """

    shortlist: int = 8
    monitor: str = "train"
    window: float = 0.5
    keep: float = 0.5
    lcb: float = 1.0

    def __post_init__(self) -> None:
        _check_count("shortlist", self.shortlist)
        _check_monitor(self.monitor)
        _check_frac("window", self.window)
        if not (isinstance(self.keep, int | float) and 0 < self.keep < 1):
            raise O2OError(f"keep must be in (0, 1), got {self.keep!r}")
        _check_nonneg("lcb", self.lcb)


class SuccessiveHalving(Tracked):
    """Fine-tune survivors equally, drop the worst by recent-window means, repeat."""

    name: ClassVar[str] = "halving"
    config_class: ClassVar[type | None] = HalvingConfig

    def __init__(self, config: HalvingConfig | None = None) -> None:
        super().__init__()
        self.config = config or HalvingConfig()
        self.monitor = self.config.monitor
        self.lcb = self.config.lcb

    def _start(self) -> None:
        self._check_budget()
        self._reset()
        c = self.config
        self.survivors = self.shortlist(c.shortlist)
        n, phases = len(self.survivors), 0
        while n > 1:
            n = max(1, math.ceil(n * c.keep))
            phases += 1
        self.phases_left = phases
        total = max(1, (self.p.budget - self.reserve) // self.iteration_cost())
        # Equal share of iterations per phase (the last survivor gets what remains).
        self.per_phase = max(len(self.survivors), total // (phases + 1)) if phases else total
        self._queue: list[int] = []
        self.phase = 0
        self._plan_phase()

    def _plan_phase(self) -> None:
        reps = max(1, self.per_phase // len(self.survivors))
        self._queue = [i for _ in range(reps) for i in self.survivors]

    def _phase_label(self) -> str:
        return f"phase {self.phase}"

    def _next(self, remaining: int) -> Action | None:
        if remaining < self.p.finetune_steps + self.reserve:
            return None
        if not self._queue and self.phases_left:
            self._reject()
            self._plan_phase()
        if not self.phases_left:
            return FineTune(self.survivors[0])  # the last survivor gets what remains
        return FineTune(self._queue.pop(0))

    def _reject(self) -> None:
        c = self.config
        order = self.ope_order()

        def score(i: int) -> tuple[float, int]:
            """Rank key of ``i``: recent-window mean (``-inf`` if unseen), then OPE rank."""
            xs = self.series.get(i, [])
            return (recent_mean(xs, c.window) if xs else -math.inf, -order.index(i))

        ranked = sorted(self.survivors, key=score, reverse=True)
        self.survivors = ranked[: max(1, math.ceil(len(ranked) * c.keep))]
        self.phases_left -= 1
        self.phase += 1

    def _final_candidate(self) -> int | None:
        if len(self.survivors) == 1:
            return self.survivors[0]
        c = self.config
        scored = [
            (recent_mean(self.series[i], c.window), i) for i in self.survivors if self.series.get(i)
        ]
        return max(scored)[1] if scored else self.survivors[0]


# -- rising-bandit index -------------------------------------------------------------------------
@dataclass(frozen=True)
class RUCBEConfig:
    """R-UCBE settings: ``window`` is the paper's epsilon, ``exploration`` its ``a``."""

    shortlist: int = 8
    monitor: str = "train"
    window: float = 0.25
    exploration: float = 1.0
    lcb: float = 1.0

    def __post_init__(self) -> None:
        _check_count("shortlist", self.shortlist)
        _check_monitor(self.monitor)
        _check_frac("window", self.window)
        _check_nonneg("exploration", self.exploration)
        _check_nonneg("lcb", self.lcb)


class RUCBE(Tracked):
    """Fine-tune the shortlisted candidate with the largest optimistic rising index.

    The index replaces Algorithm 1's AR-ARCH max-UCB: a recent-window mean
    extrapolated along its recent slope to the end of the budget, plus a
    bonus ``sigma (...) sqrt(a / h^3)``; ``sigma`` is the median standard
    error of the observations so far.
    """

    name: ClassVar[str] = "rucbe"
    config_class: ClassVar[type | None] = RUCBEConfig

    def __init__(self, config: RUCBEConfig | None = None) -> None:
        super().__init__()
        self.config = config or RUCBEConfig()
        self.monitor = self.config.monitor
        self.lcb = self.config.lcb

    def _start(self) -> None:
        self._check_budget()
        self._reset()
        self.arms = self.shortlist(self.config.shortlist)
        self.pulls = {i: 0 for i in self.arms}

    def _sigma(self) -> float:
        se = [o.sd / math.sqrt(o.n) for o in self.obs if o.sd is not None and o.n > 0]
        return float(np.median(se)) if se else 0.0

    def _next(self, remaining: int) -> Action | None:
        if remaining < self.p.finetune_steps + self.reserve:
            return None
        future = max(0, (remaining - self.reserve) // self.iteration_cost() - 1)
        sigma = self._sigma()
        order = self.ope_order()
        c = self.config
        best = max(
            self.arms,
            key=lambda i: (
                rucbe_index(self.series.get(i, []), future, c.window, sigma, c.exploration),
                -order.index(i),
            ),
        )
        self.pulls[best] += 1
        return FineTune(best)

    def _final_candidate(self) -> int | None:
        c = self.config
        scored = [
            (recent_mean(xs, c.window), self.pulls.get(i, 0), i)
            for i, xs in self.series.items()
            if xs
        ]
        if not scored:
            return None
        return max(scored)[2]


__all__ = [
    "ETCConfig",
    "ExploreThenCommit",
    "HalvingConfig",
    "RUCBE",
    "RUCBEConfig",
    "SuccessiveHalving",
    "lower_bound",
    "recent_mean",
    "rucbe_index",
]

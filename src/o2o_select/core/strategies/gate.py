"""A dataset-quality gate: OE on a dataset with skill in it, FT on one without (beyond the paper).

Why: on the real banks, OE (evaluate every pretrained candidate, keep the
best) wins wherever the dataset's behaviour policy is clearly better than a
random one; there the pool already holds a good policy and the budget is best
spent finding it.  On a ``random`` dataset no pretrained candidate is good,
and fine-tuning the OPE pick with the whole budget (FT) wins by a wide margin
(Hopper ``random``: FT 91.2 against OE 22.8 at 16K).  The strategy knows,
before spending anything, how much skill the dataset holds:

    quality = (v_B - v_random) / max(|v_B|, |v_random|, 1)

(``v_B`` the dataset's mean return, ``v_random`` a uniform-random policy's),
which is about 0 for a random dataset (-0.03 for Hopper ``random``) and
0.27--1.32 for the seven other real banks here.  Below ``threshold`` it runs
``below`` (FT), else ``above`` (OE).  Where the random policy's value is
unknown it runs ``above``.

The threshold (0.1: "within 10 % of random") was fixed from this reasoning,
not fitted; the cross-validation (``experiments/strategy_cv.py``) scores a
small grid around it on held-out environments.

Refuted out of sample (``benchmarks/gate_holdout.py``): on HalfCheetah
``random`` (quality -0.04) offline RL already yields good candidates and the
OPE pick collapses under fine-tuning (gate/FT -8.1 / -15.3 against OE's
98.4 / 90.0), so low quality does not imply that fine-tuning pays.  Kept as a
strategy (it still wins on Hopper's skill-less datasets at J), no longer
``recommended``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from o2o_select.core.errors import ConfigError
from o2o_select.core.strategies.base import Action, Outcome, Strategy


def dataset_quality(behavior_value: float, random_value: float) -> float:
    """How much better than random the dataset's behaviour policy is, scale-free.

    ``(v_B - v_random) / max(|v_B|, |v_random|, 1)``: 0 for a random dataset,
    near 1 when the behaviour policy's return dwarfs the random one's; the
    ``1`` keeps returns near zero from inflating it.
    """
    scale = max(abs(behavior_value), abs(random_value), 1.0)
    return (behavior_value - random_value) / scale


@dataclass(frozen=True)
class GateConfig:
    """Settings of :class:`DatasetGate`.

    Parameters
    ----------
    threshold
        Dataset quality (:func:`dataset_quality`) below which ``below`` runs.
    below, above
        The strategies for a dataset without and with skill in it (any
        registered strategy without settings of its own: ``ft``, ``oe``, ...).
    """

    threshold: float = 0.1
    below: str = "ft"
    above: str = "oe"

    def __post_init__(self) -> None:
        from o2o_select.core.strategies import STRATEGIES

        for key in ("below", "above"):
            name = getattr(self, key)
            cls = STRATEGIES.get(name)
            if cls is None or name in ("gate", "recommended"):
                raise ConfigError(f"{key} must be a registered strategy, got {name!r}")
            if cls.config_class is not None or cls.takes_forecast_config or cls.needs_oracle:
                raise ConfigError(f"{key}: {name!r} has settings or needs an oracle; use oe, ft")


class DatasetGate(Strategy):
    """OE or FT, chosen before any interaction by how much skill the dataset holds."""

    name: ClassVar[str] = "gate"
    config_class: ClassVar[type | None] = GateConfig

    def __init__(self, config: GateConfig | None = None) -> None:
        super().__init__()
        self.config = config or GateConfig()
        self.inner: Strategy | None = None
        self.quality: float | None = None

    @classmethod
    def _arms(cls) -> tuple[type[Strategy], type[Strategy]]:
        from o2o_select.core.strategies import STRATEGIES

        c = GateConfig()
        return STRATEGIES[c.below], STRATEGIES[c.above]

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """The larger of the two default arms' minimums (which one runs is known only online)."""
        return max(a.minimum_budget(finetune_steps, eval_steps, n_candidates) for a in cls._arms())

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        below, above = cls._arms()
        return f" (it may run {below.name} or {above.name})"

    def _start(self) -> None:
        from o2o_select.core.strategies import STRATEGIES

        rv = self.p.random_value
        self.quality = None if rv is None else dataset_quality(self.p.behavior_value, rv)
        low = self.quality is not None and self.quality < self.config.threshold
        self.inner = STRATEGIES[self.config.below if low else self.config.above]()
        self.inner.start(self.p, self.rng)
        self.history = self.inner.history  # the arm's records, shared

    def _arm(self) -> Strategy:
        if self.inner is None:
            raise RuntimeError("strategy used before start()")
        return self.inner

    @property
    def chosen(self) -> str:
        """The name of the strategy the gate runs."""
        return self._arm().name

    def ask(self, remaining: int) -> Action | None:
        """The chosen arm's next action."""
        return self._arm().ask(remaining)

    def tell(self, action: Action, outcome: Outcome) -> None:
        """Pass the outcome to the chosen arm."""
        self._arm().tell(action, outcome)

    def recommend(self) -> tuple[int, int, float | None]:
        """The chosen arm's pick."""
        return self._arm().recommend()

    def describe(self) -> dict[str, Any]:
        """What the gate saw and chose (for reports)."""
        return {"quality": self.quality, "threshold": self.config.threshold, "ran": self.chosen}

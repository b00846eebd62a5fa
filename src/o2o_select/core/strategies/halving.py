"""Successive halving (rising successive rejects with halving phases).

It follows [1]_ on the shared :class:`~o2o_select.core.strategies.tracked.Tracked` frame.

References
----------
.. [1] Z. Karnin, T. Koren and O. Somekh, "Almost Optimal Exploration in Multi-Armed
   Bandits", ICML 2013 (successive halving).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from o2o_select.core.errors import O2OError
from o2o_select.core.strategies.base import Action, FineTune
from o2o_select.core.strategies.tracked import (
    Tracked,
    _check_count,
    _check_frac,
    _check_monitor,
    _check_nonneg,
    recent_mean,
)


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


__all__ = ["HalvingConfig", "SuccessiveHalving"]

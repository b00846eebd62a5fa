"""A rising-bandit index, R-UCBE [1]_, on the shared frame (:class:`.tracked.Tracked`).

References
----------
.. [1] M. Mussi, A. Montenegro, F. Trovò, M. Restelli and A. M. Metelli, "Best Arm
   Identification for Stochastic Rising Bandits", ICML 2024 (R-SR, R-UCBE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from o2o_select.core.strategies.base import Action, FineTune
from o2o_select.core.strategies.tracked import (
    Tracked,
    _check_count,
    _check_frac,
    _check_monitor,
    _check_nonneg,
    recent_mean,
)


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


__all__ = ["RUCBE", "RUCBEConfig", "rucbe_index"]

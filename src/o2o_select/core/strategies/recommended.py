"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the strategy -- a family and setting, or a baseline --
with the best mean score on the other envs' real banks): fitted on every
committed real bank, it picks the strategy below
(``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``; a test keeps the
two equal).  Replace them, with the evidence, when a better one wins.

On the four real banks of 2026-12-14 (Hopper, HalfCheetah, Walker2D medium of
the small suite, Pendulum medium) that is plain online evaluation: FQE ranks
the suite's candidates no better than chance or backwards (Spearman rho with
the true pretrained value -0.05, -0.26, -0.76), so what trusts an OPE
shortlist misses the best candidates, and at these budgets a better estimate
of every pretrained candidate is worth more than fine-tuning one of them.
"""

from __future__ import annotations

from typing import Any

#: Registry name of the recommended strategy.
RECOMMENDED = "oe"
#: Its settings (``None``: a strategy without settings).
RECOMMENDED_CONFIG: Any = None

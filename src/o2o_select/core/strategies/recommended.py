"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the family and setting with the best mean score on
the other envs' real banks): fitted on every committed real bank, it picks the
setting below (``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``;
a test keeps the two equal).  Replace them, with the evidence, when a better
one wins.
"""

from __future__ import annotations

from o2o_select.core.strategies.adaptive import ETCConfig

#: Registry name of the recommended strategy.
RECOMMENDED = "etc"
#: Its settings: explore the 8 best OPE candidates with 1/8 of the budget (as many of them
#: as full evaluations allow), fine-tune the winner with the rest, deploy by lower bound.
RECOMMENDED_CONFIG = ETCConfig(shortlist=8, explore_fraction=0.125, check_every=0, lcb=1.0)

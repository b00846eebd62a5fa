"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the strategy -- a family and setting, or a baseline --
with the best mean score on the other envs' real banks): fitted on every
committed real bank, it picks the strategy below
(``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``; a test keeps the
two equal).  Replace them, with the evidence, when a better one wins.

Today that is cover-then-commit with every candidate covered: evaluate each
pretrained candidate once (OE's look), then fine-tune the best with what is
left, checking it every 4 iterations, and deploy the policy with the best
greedy estimate; when the budget cannot pay for 4 fine-tuning iterations
after the cover it is OE.  The evidence -- which banks, the cross-validated
scores against OE, FT and Algorithm 1, and how the choice moved as banks
landed (the gate, then OE, then cover) -- is in ``benchmarks/RESULTS.md``
("Which strategy wins on real banks" and "How ``recommended`` was chosen").
"""

from __future__ import annotations

from typing import Any

from o2o_select.core.strategies.cover import CoverConfig

#: Registry name of the recommended strategy.
RECOMMENDED = "cover"
#: Its settings (``None``: a strategy without settings).
RECOMMENDED_CONFIG: Any = CoverConfig(shortlist=0, min_commit=4, check_every=4, lcb=0.0)

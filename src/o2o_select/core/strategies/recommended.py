"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the strategy -- a family and setting, or a baseline --
with the best mean score on the other envs' real banks): fitted on every
committed real bank, it picks the strategy below
(``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``; a test keeps the
two equal).  Replace them, with the evidence, when a better one wins.

On the 21 real banks of 2026-12-17 (the small suite's sixteen seed-0
pairs, the four bullet envs x all four kinds, and the seed-1 ``medium`` pair
of each env; Pendulum medium) that is
cover-then-commit with every candidate covered: evaluate each pretrained
candidate once (OE's look), then fine-tune the best with what is left,
checking it every 4 iterations, and deploy the policy with the best greedy
estimate.  When the budget cannot pay for 4
fine-tuning iterations after the cover it is OE.  Cross-validated (the
setting chosen without the bank's env), mean normalised score at J/2 / J:
cover 65.3 / 60.2, OE 65.3 / 60.1 (P(cover > OE) 0.50 / 0.47: a tie), FT
17.5 / 37.2, Algorithm 1 17.5 / 39.6.  It is OE where OE is right and takes
part of FT's gain where fine-tuning the best pretrained candidate pays.

History.  From nine banks the procedure chose the gate (OE on a dataset whose
behaviour policy is clearly better than random, FT on one that is not), which
won by 16 points at J on Hopper random and medium-replay.  Its first
out-of-sample bank, HalfCheetah random, refuted it
(``benchmarks/gate_holdout.py``): that dataset is no better than random either,
yet offline RL on it already yields good candidates and the OPE pick collapses
under fine-tuning, so the gate's FT scores -8.1 / -15.3 against OE's
98.4 / 90.0.  With that bank in the fit the procedure returned to OE (ten to
fourteen banks); with Ant random, the fifteenth, it chooses cover (and
with Ant medium-expert and medium-replay, and the four second seeds).  The gate
stays available (``--strategy gate``).
"""

from __future__ import annotations

from typing import Any

from o2o_select.core.strategies.adaptive import CoverConfig

#: Registry name of the recommended strategy.
RECOMMENDED = "cover"
#: Its settings (``None``: a strategy without settings).
RECOMMENDED_CONFIG: Any = CoverConfig(shortlist=0, min_commit=4, check_every=4, lcb=0.0)

"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the strategy -- a family and setting, or a baseline --
with the best mean score on the other envs' real banks): fitted on every
committed real bank, it picks the strategy below
(``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``; a test keeps the
two equal).  Replace them, with the evidence, when a better one wins.

On the ten real banks of 2026-12-15 (nine of the small suite: Hopper,
HalfCheetah, Walker2D medium and medium-expert, Hopper random and
medium-replay, HalfCheetah random; Pendulum medium) that is OE: evaluate every
candidate as it is and deploy the best.  Mean normalised score, J/2 / J
budgets: OE 75.2 / 67.0, FT 44.7 / 56.6, Algorithm 1 20.5 / 39.4, the
dataset-quality gate (CV) 64.7 / 70.9.

History.  From nine banks the procedure chose the gate (OE on a dataset whose
behaviour policy is clearly better than random, FT on one that is not), which
won by 16 points at J on Hopper random and medium-replay.  Its first
out-of-sample bank, HalfCheetah random, refuted it
(``benchmarks/gate_holdout.py``): that dataset is no better than random either,
yet offline RL on it already yields good candidates and the OPE pick collapses
under fine-tuning, so the gate's FT scores -8.1 / -15.3 against OE's
98.4 / 90.0.  With that bank in the fit, the procedure returns to OE.  The gate
stays available (``--strategy gate``); on Hopper's skill-less datasets it still
wins at J.
"""

from __future__ import annotations

from typing import Any

#: Registry name of the recommended strategy.
RECOMMENDED = "oe"
#: Its settings (``None``: a strategy without settings).
RECOMMENDED_CONFIG: Any = None

"""The strategy behind the stable alias ``recommended`` (the default of ``o2o run``).

Chosen by the procedure that ``benchmarks/strategy_cv.sh`` cross-validates
(leave one env out: pick the strategy -- a family and setting, or a baseline --
with the best mean score on the other envs' real banks): fitted on every
committed real bank, it picks the strategy below
(``benchmarks/results/strategy-cv/cv.json``, ``fitted.auto``; a test keeps the
two equal).  Replace them, with the evidence, when a better one wins.

On the nine real banks of 2026-12-15 (eight of the small suite: Hopper,
HalfCheetah, Walker2D medium and medium-expert, Hopper random and
medium-replay; Pendulum medium) that is the dataset-quality gate
(:mod:`o2o_select.core.strategies.gate`): OE on a dataset whose behaviour
policy is clearly better than random, FT on one that is not.  OE wins wherever
the pool already holds a good policy (FQE ranks those pools no better than
chance, so every candidate is worth an evaluation); on Hopper random and
medium-replay, whose behaviour policies are no better than random, fine-tuning
the OPE pick wins by 67--75 points at the larger budget.  Mean normalised
score, J/2 / J budgets: gate 72.8 / 80.4, OE 72.6 / 64.5, FT 50.6 / 64.6.

Caveats.  The thresholds 0.05, 0.1 and 0.25 tie on every committed bank (no
bank's quality lies between them), so 0.25 is the fit's tie-break, not a
measured optimum.  Leave-one-env-out cannot credit the gate: only Hopper has
datasets without skill, and with Hopper held out the gate and OE tie on the
other envs (the procedure then picks ``oe``), so ``auto (CV)`` equals OE; the
gate's own CV column (threshold chosen on the other envs) is the figure above.
"""

from __future__ import annotations

from typing import Any

from o2o_select.core.strategies.gate import GateConfig

#: Registry name of the recommended strategy.
RECOMMENDED = "gate"
#: Its settings (``None``: a strategy without settings).
RECOMMENDED_CONFIG: Any = GateConfig(threshold=0.25, below="ft", above="oe")

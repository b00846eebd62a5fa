"""The RL backend: datasets, candidate pool, OPE, fine-tuning, evaluation (d3rlpy).

Needs the ``rl`` extra (and a torch build installed beforehand).
"""

#: Std of the Gaussian exploration noise for candidates whose ``sample_action`` is
#: deterministic (ReBRAC, TD3+BC, ...), relative to half the action range.  Beyond the
#: paper, which does not say how such policies explore; 0.1 is TD3's usual noise.
EXPLORE_STD = 0.1

"""The RL backend: datasets, candidate pool, OPE, fine-tuning, evaluation (d3rlpy).

Needs the ``rl`` extra (and a torch build installed beforehand).
"""

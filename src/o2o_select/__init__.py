"""o2o-select: adaptive policy selection and fine-tuning under interaction budgets.

The package is layered:

* :mod:`o2o_select.core` -- the decision core (forecast models, strategies,
  budget ledger, curve banks).  Pure numpy/arch; no torch, no gymnasium.
* :mod:`o2o_select.rl` -- the RL backend on d3rlpy (datasets, candidate pool,
  OPE, fine-tuning, evaluation).  Needs the ``rl`` extra.
* :mod:`o2o_select.experiments` -- replay, tables, figures and live runs.
* :mod:`o2o_select.cli` -- the ``o2o`` command.
"""

__version__ = "0.1.0"

"""The dataset kinds this package makes, in one module that imports nothing.

The CLI checks ``--dataset`` / ``KIND`` arguments against :data:`KINDS` without
loading numpy or h5py, so ``o2o --help`` stays light.
"""

#: D4RL-style dataset kinds (:func:`o2o_select.rl.behavior.make_datasets`), in seed order.
KINDS = ("random", "medium", "medium-replay", "medium-expert", "expert")

"""Offline datasets: load D4RL / Minari / d3rlpy files, save D4RL-format HDF5, make new ones.

One module per idea; this package re-exports their public names:

* :mod:`~o2o_select.rl.datasets.model` -- :class:`LoadedDataset` and the file vocabulary;
* :mod:`~o2o_select.rl.datasets.d3` -- a quiet d3rlpy import and the action scaler of an env;
* :mod:`~o2o_select.rl.datasets.arrays` -- a dataset from flat D4RL-style arrays;
* :mod:`~o2o_select.rl.datasets.load` -- reading the three file layouts;
* :mod:`~o2o_select.rl.datasets.save` -- writing D4RL-format HDF5;
* :mod:`~o2o_select.rl.datasets.make` -- new datasets from a behaviour-SAC run.

Every loader returns a :class:`LoadedDataset` wrapping a d3rlpy ``ReplayBuffer``
(an ``InfiniteBuffer`` of ``Episode`` objects) plus the file's provenance.

Notes
-----
*Transition counting.*  ``n_transitions`` is always ``ReplayBuffer.transition_count``: the number of
``(s, a, r, s')`` tuples d3rlpy can sample.  d3rlpy stores one observation row
per action, so a timed-out episode of ``L`` rows normally yields ``L - 1``
transitions (its last row only serves as a next observation).  When the final
next observation of a timed-out episode is known -- the ``next_observations``
key of a D4RL file, the ``N + 1``-th observation of a Minari episode -- the
loader appends it as an extra row (with a copy of the last action and reward 0,
both never sampled) so that all ``L`` transitions are kept.  Files written by
:func:`save_dataset` always carry ``next_observations``, hence a dataset made
with ``n_transitions=n`` has exactly ``n`` HDF5 rows and loads back with
exactly ``n`` transitions.

*Partial episodes.*  Generated datasets stop collecting after exactly ``n`` steps, so their last
episode is usually cut short.  Its index is stored in the provenance key
``partial_episodes``; :attr:`LoadedDataset.behavior_value` and
:meth:`LoadedDataset.return_stats` skip such episodes (unless every episode is
partial) because a cut episode's return is not an episode return.  Episodes
whose *start* was cut (``cut_start_episodes``; the FIFO window of
``medium-replay``) are also left out of :attr:`LoadedDataset.initial_observations`.
Foreign files without this provenance count every episode.
"""

from o2o_select.rl.datasets.arrays import dataset_from_arrays
from o2o_select.rl.datasets.config import DatasetConfig
from o2o_select.rl.datasets.d3 import action_scaler_for, import_d3rlpy
from o2o_select.rl.datasets.load import (
    D4RL_KEYS,
    MINARI_KEYS,
    detect_format,
    load_dataset,
    max_dataset_bytes,
)
from o2o_select.rl.datasets.make import make_dataset, make_datasets
from o2o_select.rl.datasets.model import FORMAT_ATTR, FORMATS, PROVENANCE_ATTR, LoadedDataset
from o2o_select.rl.datasets.save import save_dataset, to_flat_arrays
from o2o_select.rl.kinds import KINDS

__all__ = [
    "D4RL_KEYS",
    "FORMATS",
    "FORMAT_ATTR",
    "KINDS",
    "MINARI_KEYS",
    "PROVENANCE_ATTR",
    "LoadedDataset",
    "action_scaler_for",
    "dataset_from_arrays",
    "detect_format",
    "import_d3rlpy",
    "load_dataset",
    "make_dataset",
    "make_datasets",
    "DatasetConfig",
    "max_dataset_bytes",
    "save_dataset",
    "to_flat_arrays",
]

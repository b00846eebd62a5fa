"""New datasets of a kind in :data:`~o2o_select.rl.kinds.KINDS`.

See :mod:`o2o_select.rl.behavior` for how they are made.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from o2o_select.rl.datasets.model import LoadedDataset


def make_datasets(
    env_id: str,
    kinds: Sequence[str],
    n_transitions: int,
    seed: int = 0,
    **kwargs: Any,
) -> dict[str, LoadedDataset]:
    """Make several D4RL-style datasets from one behaviour-SAC run.

    See :func:`o2o_select.rl.behavior.make_datasets` for the parameters.
    """
    from o2o_select.rl import behavior

    return behavior.make_datasets(env_id, kinds, n_transitions, seed=seed, **kwargs)


def make_dataset(
    env_id: str, kind: str, n_transitions: int, seed: int = 0, **kwargs: Any
) -> LoadedDataset:
    """Make one D4RL-style dataset of a kind in :data:`KINDS`.

    See :func:`o2o_select.rl.behavior.make_datasets` for the keyword arguments
    (``sac_steps``, ``hidden``, ``batch_size``, ``progress``, ...).
    """
    return make_datasets(env_id, [kind], n_transitions, seed=seed, **kwargs)[kind]

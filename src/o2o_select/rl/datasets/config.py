"""How a dataset is made: the behaviour SAC and the D4RL recipe, one frozen table.

``o2o dataset make`` (options or ``--config``), the experiment configs'
``[dataset]`` table and ``OfflineConfig``'s dataset keys take their defaults
from :class:`DatasetConfig`; :func:`~o2o_select.rl.datasets.make_datasets`
takes the same settings as keyword arguments (:meth:`DatasetConfig.make_kwargs`).
Imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from o2o_select.core.checks import check_hidden_sizes
from o2o_select.core.errors import ConfigError

#: The behaviour SAC's uniform warm-up when ``random_steps`` is unset: a tenth of
#: ``sac_steps``, at most this many (:func:`warmup_steps`).
RANDOM_STEPS_CAP = 10_000


def warmup_steps(sac_steps: int, random_steps: int | None) -> int:
    """The behaviour SAC's uniform-random warm-up steps: ``random_steps``, or when unset
    ``min(RANDOM_STEPS_CAP, sac_steps // 10)``."""
    return min(RANDOM_STEPS_CAP, sac_steps // 10) if random_steps is None else int(random_steps)


@dataclass(frozen=True)
class DatasetConfig:
    """How datasets are made: one behaviour-SAC run per (env, seed) serves every kind.

    Parameters
    ----------
    n_transitions
        Transitions in each dataset (D4RL: 1M).
    sac_steps
        Behaviour-SAC training env steps (D4RL: 1M).
    sac_hidden, sac_batch_size
        The behaviour SAC's hidden sizes and batch size.
    snapshots
        SAC snapshots taken evenly over training (the ``medium`` policy is the
        snapshot nearest half the final return, as in D4RL).
    eval_episodes
        Episodes per snapshot evaluation.
    random_episodes
        Episodes for the random policy's value.
    random_steps
        SAC's uniform warm-up steps; ``None``: :func:`warmup_steps`'s default.
    max_episode_steps
        Overrides the env's time limit everywhere (dataset, fine-tuning,
        evaluation); ``None`` keeps the env's (1000 for the bullet envs).
    medium_range
        ``(lo, hi)``: refuse to make the SAC kinds when the ``medium`` snapshot's
        position (:func:`~o2o_select.rl.behavior.medium_position`: 0 at the random
        policy, 1 at the SAC's best snapshot) falls outside ``[lo, hi]``, or when
        the SAC never beat the random policy; ``None`` (the default) only records
        the position.  A gate, not a recipe setting: it changes no dataset it
        lets through, so it is not part of a dataset's stage key.
    """

    n_transitions: int = 1_000_000
    sac_steps: int = 1_000_000
    sac_hidden: tuple[int, ...] = (256, 256)
    sac_batch_size: int = 256
    snapshots: int = 10
    eval_episodes: int = 5
    random_episodes: int = 10
    random_steps: int | None = None
    max_episode_steps: int | None = None
    medium_range: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_hidden_sizes(self.sac_hidden, "sac_hidden")  # bounded: no allocation failure later
        r = self.medium_range
        if r is not None and not (
            len(r) == 2 and all(0.0 <= float(x) <= 1.0 for x in r) and float(r[0]) < float(r[1])
        ):
            raise ConfigError(
                f"[dataset] medium_range: must be [lo, hi] with 0 <= lo < hi <= 1, got {list(r)}"
            )

    def make_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``make_datasets`` beside ``env_id`` and ``kinds``."""
        return {
            "n_transitions": self.n_transitions,
            "sac_steps": self.sac_steps,
            "hidden": list(self.sac_hidden),
            "batch_size": self.sac_batch_size,
            "n_snapshots": self.snapshots,
            "eval_episodes": self.eval_episodes,
            "random_episodes": self.random_episodes,
            "random_steps": self.random_steps,
            "max_episode_steps": self.max_episode_steps,
            "medium_range": self.medium_range,
        }

"""What candidates *do*: greedy actions on one fixed sample of dataset states.

Banks record them (``probe_states`` / ``probe_actions``) and live arenas
compute them, so strategies can compare policies by behaviour (A-OPS's
policy-similarity kernel).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def probe_sample(dataset: Any, n: int, seed: int) -> list[list[float]]:
    """``n`` dataset observations drawn without replacement (seeded), as plain lists.

    ``dataset``: a d3rlpy dataset or the path of a ``ReplayBuffer.dump``.
    """
    from o2o_select.rl.pool import load_dataset_arg

    ds = load_dataset_arg(dataset)
    obs = np.concatenate(
        [
            np.asarray(e.observations, dtype=np.float64).reshape(len(e.observations), -1)
            for e in ds.episodes
        ]
    )
    rng = np.random.default_rng([int(seed), 0x9B0BE])
    idx = np.sort(rng.choice(len(obs), size=min(n, len(obs)), replace=False))
    return obs[idx].tolist()


def probe_actions(pretrained: Path | str, states: Any) -> list[list[float]]:
    """Greedy actions (``predict``) of a saved candidate on ``states``, as plain lists."""
    from o2o_select.rl.pool import load_policy, quiet_d3rlpy

    quiet_d3rlpy()

    algo = load_policy(pretrained, "cpu:0", required=True)
    acts = algo.predict(np.asarray(states, dtype=np.float32))
    return np.asarray(acts, dtype=np.float64).reshape(len(states), -1).tolist()

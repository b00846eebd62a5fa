"""Tiny real datasets and specs for the RL backend tests (random-policy rollouts)."""

from __future__ import annotations

import numpy as np
import pytest

from o2o_select.rl.envs import make_env
from o2o_select.rl.pool import CandidateSpec, quiet_d3rlpy  # d3rlpy itself is imported lazily

TINY = {"hidden_units": [32, 32], "batch_size": 32}


def random_dataset(env_id: str, n_rows: int, seed: int, max_len: int | None = None):
    """An ``MDPDataset`` of ``n_rows`` uniform-random transitions on ``env_id``.

    ``max_len`` cuts episodes early (as timeouts) to get more, shorter episodes.
    """
    quiet_d3rlpy()
    from d3rlpy.dataset import MDPDataset

    env = make_env(env_id, seed)
    obs, _ = env.reset(seed=seed)
    obs_l, act_l, rew_l, term_l, tout_l = [], [], [], [], []
    length = 0
    for k in range(n_rows):
        a = env.action_space.sample()
        nxt, r, term, trunc, _ = env.step(a)
        length += 1
        last = k == n_rows - 1
        trunc = bool(trunc or last or (max_len is not None and length >= max_len))
        obs_l.append(np.asarray(obs, np.float32))
        act_l.append(np.asarray(a, np.float32))
        rew_l.append(float(r))
        term_l.append(float(term))
        tout_l.append(float(trunc and not term))
        if term or trunc:
            obs, _ = env.reset()
            length = 0
        else:
            obs = nxt
    env.close()
    return MDPDataset(
        observations=np.stack(obs_l),
        actions=np.stack(act_l),
        rewards=np.asarray(rew_l, np.float32),
        terminals=np.asarray(term_l, np.float32),
        timeouts=np.asarray(tout_l, np.float32),
    )


@pytest.fixture(scope="session")
def pendulum_ds():
    """Pendulum-v1 (actions ±2, no terminals): 6 episodes of 50 steps."""
    return random_dataset("Pendulum-v1", 300, seed=0, max_len=50)


@pytest.fixture(scope="session")
def ip_ds():
    """InvertedPendulumBulletEnv-v0 (actions ±1, episodes terminate early)."""
    return random_dataset("InvertedPendulumBulletEnv-v0", 300, seed=1)


def tiny(name: str, algo: str, **extra) -> CandidateSpec:
    """A [32, 32], batch-32 spec."""
    ov = dict(TINY)
    if algo.lower() == "calql":
        ov["n_action_samples"] = 2
    ov.update(extra)
    return CandidateSpec(name, algo, ov)


@pytest.fixture(scope="session")
def tiny_spec():
    """The :func:`tiny` spec factory (test modules cannot import conftest reliably)."""
    return tiny

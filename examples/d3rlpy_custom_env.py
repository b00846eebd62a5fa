"""Select among d3rlpy candidates on a custom environment object (not registered).

A tiny point-mass env (a gymnasium.Env subclass), a random dataset, two d3rlpy
candidates pretrained offline for a few hundred steps; then the selection
fine-tunes (``fit_online``) and evaluates them on the env object under a budget
of online transitions.  Pendulum-size and seconds long; real runs use the
paper's 10K + 10K per iteration.  Run: python examples/d3rlpy_custom_env.py [DIR]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import d3rlpy
import gymnasium as gym
import numpy as np

import o2o_select


class PointMass(gym.Env):
    """Push a unit mass to the origin: obs (x, v), action a force in [-1, 1], 50 steps."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-1.0, 1.0, 2).astype(np.float32)
        self.t = 0
        return self.state.copy(), {}

    def step(self, action):
        x, v = self.state
        v = float(np.clip(v + 0.1 * float(np.clip(action[0], -1, 1)), -10, 10))
        x = float(np.clip(x + 0.1 * v, -10, 10))
        self.state = np.array([x, v], np.float32)
        self.t += 1
        return self.state.copy(), -(x * x) - 0.1 * v * v, False, self.t >= 50, {}


def random_dataset(env: gym.Env, n: int, seed: int) -> d3rlpy.dataset.ReplayBuffer:
    """``n`` uniform-random transitions, as a d3rlpy dataset."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list] = {"o": [], "a": [], "r": [], "d": [], "t": []}
    for k in range(n):
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        trunc = trunc or k == n - 1
        for key, val in zip("oardt", (obs, a, r, term, trunc and not term), strict=True):
            rows[key].append(val)
        obs = env.reset()[0] if term or trunc else nxt
    return d3rlpy.dataset.MDPDataset(
        np.stack(rows["o"]),
        np.stack(rows["a"]),
        np.asarray(rows["r"], np.float32),
        np.asarray(rows["d"], np.float32),
        timeouts=np.asarray(rows["t"], np.float32),
    )


def main(folder: Path) -> o2o_select.SelectionResult:
    env = PointMass()
    dataset = random_dataset(env, 500, seed=0)
    d3rlpy.seed(0)
    tiny = {"batch_size": 32}
    nets = d3rlpy.models.VectorEncoderFactory(hidden_units=[32, 32])
    models = {
        "iql": d3rlpy.algos.IQLConfig(
            actor_encoder_factory=nets,
            critic_encoder_factory=nets,
            value_encoder_factory=nets,
            **tiny,
        ).create(device="cpu:0"),
        "td3bc": d3rlpy.algos.TD3PlusBCConfig(
            actor_encoder_factory=nets, critic_encoder_factory=nets, **tiny
        ).create(device="cpu:0"),
    }
    for m in models.values():  # the offline stage: pretrain on the dataset
        m.fit(
            dataset,
            n_steps=200,
            n_steps_per_epoch=200,
            show_progress=False,
            logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
        )
    sel = o2o_select.create_selection(
        models,
        behavior_value=None,  # the dataset's mean episode return
        budget=1_200,
        finetune_steps=100,
        eval_steps=100,
        strategy="recommended",  # cover: look at each, then fine-tune the best
        dataset=dataset,
        env=env,  # the object itself; a factory (e.g. PointMass) works too
        workdir=folder / "candidates",
        storage=folder / "selection.jsonl",
        seed=0,
    )
    res = sel.optimize()
    print(
        f"selected {res.name} checkpoint {res.checkpoint} (estimate {res.estimate:.2f}); "
        f"spent {res.spent} of {res.budget} transitions"
    )
    return res


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()))

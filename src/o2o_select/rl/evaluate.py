"""Greedy online evaluation of a d3rlpy policy: by transitions or by episodes.

The budget is counted in environment transitions, so :func:`evaluate_transitions`
performs *exactly* ``n`` ``env.step`` calls.  :class:`StepCounter` counts them
independently, so tests (and the live arena) can prove the ledger matches the
interaction that really happened.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from o2o_select.core.checks import is_positive_int
from o2o_select.core.errors import O2OError


class PartialEpisodeWarning(UserWarning):
    """No episode completed within an evaluation; the partial return was used."""


@dataclass
class EvalResult:
    """Outcome of a greedy rollout.

    Attributes
    ----------
    returns, lengths
        Undiscounted return and length of every *completed* episode.
    estimate
        Mean of ``returns``; the partial episode's return if none completed.
    n_episodes
        ``len(returns)``.
    partial_return, partial_length
        The episode cut off by the transition budget (``partial_length == 0``:
        none).  Its transitions are spent but it is not part of the mean.
    steps
        ``env.step`` calls made.
    """

    returns: list[float]
    lengths: list[int]
    estimate: float
    n_episodes: int
    partial_return: float = 0.0
    partial_length: int = 0
    steps: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (curve-bank style ``returns``/``lengths`` plus extras)."""
        return {
            "returns": list(self.returns),
            "lengths": list(self.lengths),
            "estimate": self.estimate,
            "n_episodes": self.n_episodes,
            "partial_return": self.partial_return,
            "partial_length": self.partial_length,
            "steps": self.steps,
        }


class StepCounter(gym.Wrapper):  # type: ignore[type-arg]
    """Counts ``step`` calls and records the episodes completed through it.

    Attributes
    ----------
    steps
        Total ``step`` calls since construction.
    episode_returns, episode_lengths
        Completed episodes (terminated or truncated) since the last
        :meth:`clear_episodes`.
    """

    def __init__(self, env: gym.Env) -> None:  # type: ignore[type-arg]
        super().__init__(env)
        self.steps = 0
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []
        self._ret = 0.0
        self._len = 0

    def reset(self, **kwargs: Any) -> Any:
        """Reset the env and the running episode's return and length."""
        self._ret, self._len = 0.0, 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        """Step the env, counting the transition and recording each episode that ends."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        self._ret += float(reward)
        self._len += 1
        if terminated or truncated:
            self.episode_returns.append(self._ret)
            self.episode_lengths.append(self._len)
            self._ret, self._len = 0.0, 0
        return obs, reward, terminated, truncated, info

    def clear_episodes(self) -> None:
        """Forget the recorded episodes (the step count is kept)."""
        self.episode_returns = []
        self.episode_lengths = []


def _act(algo: Any, obs: Any) -> np.ndarray:
    return algo.predict(np.asarray(obs, dtype=np.float32)[None])[0]  # type: ignore[no-any-return]


def _rollout(
    algo: Any, env: Any, seed: int, done: Callable[[int, int], bool]
) -> tuple[list[float], list[int], float, int, int]:
    """Greedy rollout from a ``seed``-ed reset until ``done(steps, episodes)``.

    Returns ``(returns, lengths, partial_return, partial_length, steps)``; the
    env is reset (unseeded) after each completed episode unless done.
    """
    obs, _ = env.reset(seed=int(seed))
    env.action_space.seed(int(seed))
    returns: list[float] = []
    lengths: list[int] = []
    ret, length, steps = 0.0, 0, 0
    while not done(steps, len(returns)):
        obs, r, term, trunc, _ = env.step(_act(algo, obs))
        steps += 1
        ret += float(r)
        length += 1
        if term or trunc:
            returns.append(ret)
            lengths.append(length)
            ret, length = 0.0, 0
            if not done(steps, len(returns)):
                obs, _ = env.reset()
    return returns, lengths, ret, length, steps


def evaluate_transitions(algo: Any, env: Any, n: int, seed: int) -> EvalResult:
    """Roll the greedy policy out for exactly ``n`` environment transitions.

    The env is reset with ``seed`` first and unseeded afterwards.  The episode
    still running after ``n`` steps is reported as ``partial_*`` and left out
    of the mean; if no episode completes, the estimate is that partial return
    and a :class:`PartialEpisodeWarning` is emitted.

    Raises
    ------
    O2OError
        If ``n`` is not a positive integer.
    """
    if not is_positive_int(n, numpy_ints=True):
        raise O2OError(f"evaluation needs a positive number of transitions, got {n!r}")
    returns, lengths, ret, length, _ = _rollout(algo, env, seed, lambda steps, _eps: steps >= n)
    if returns:
        estimate = float(np.mean(returns))
    else:
        warnings.warn(
            f"no episode completed in {n} evaluation transitions; "
            f"using the partial return of {length} steps",
            PartialEpisodeWarning,
            stacklevel=2,
        )
        estimate = ret
    return EvalResult(returns, lengths, estimate, len(returns), ret, length, int(n))


def evaluate_episodes(
    algo: Any, env: Any, n_episodes: int, seed: int, max_steps: int | None = None
) -> EvalResult:
    """Roll the greedy policy out for ``n_episodes`` full episodes (curve banks).

    ``max_steps`` optionally caps the total transitions (for envs without a
    time limit); an episode cut by it is reported as ``partial_*``.

    Raises
    ------
    O2OError
        If ``n_episodes`` is not a positive integer.
    """
    if not is_positive_int(n_episodes, numpy_ints=True):
        raise O2OError(f"evaluation needs a positive number of episodes, got {n_episodes!r}")
    returns, lengths, ret, length, steps = _rollout(
        algo,
        env,
        seed,
        lambda steps, eps: eps >= n_episodes or (max_steps is not None and steps >= max_steps),
    )
    res = EvalResult(
        returns=returns, lengths=lengths, estimate=float("nan"), n_episodes=0, steps=steps
    )
    res.partial_return, res.partial_length = ret, length
    res.n_episodes = len(res.returns)
    res.estimate = float(np.mean(res.returns)) if res.returns else ret
    return res


def check_policy_fits_env(algo: Any, env_id: str, path: Path) -> None:
    """Refuse, in one line, a policy whose observation or action shape is not ``env_id``'s.

    Without it, torch fails on the first forward pass with a shape ``RuntimeError``.
    """
    from o2o_select.rl.envs import make_env

    impl = getattr(algo, "impl", None)
    if impl is None:
        return
    env = make_env(env_id, 0)
    try:
        obs = tuple(env.observation_space.shape or ())
        act = env.action_space.shape
    finally:
        env.close()
    want_act = int(np.prod(act)) if act else None
    got_obs = tuple(impl.observation_shape)
    if got_obs != obs or (want_act is not None and int(impl.action_size) != want_act):
        raise O2OError(
            f"{path}: the policy takes observations of shape {got_obs} and gives "
            f"{impl.action_size} actions, but {env_id} has observations of shape {obs} and "
            f"{want_act} actions; evaluate it on the env it was trained for"
        )


def evaluate_policy_file(
    path: Path,
    env_id: str,
    episodes: int,
    seed: int,
    warn: Callable[[str], None] | None = None,
    trust_pickle: bool = False,
) -> dict[str, Any]:
    """Load a saved policy and roll it out greedily for ``episodes`` full episodes.

    The safe format (``x.pt`` + ``x.json``: tensors and JSON, no code) is
    preferred where it exists.  A ``.d3`` is a pickle (loading it runs whatever
    code it holds), so, as torch's ``weights_only=True`` default does, one without
    a verified sha256 record is refused unless ``trust_pickle`` (then loaded
    with a warning, ``warn``).

    Returns
    -------
    dict
        ``episodes``, ``mean``, ``sd`` (population) and the ``returns``.

    Raises
    ------
    O2OError
        If the file is missing, its recorded sha256 does not match or is
        missing (without ``trust_pickle``), or the policy's observation or action
        shape is not the env's.
    """
    from o2o_select.core.fsutil import check_sha256
    from o2o_select.rl.envs import make_env
    from o2o_select.rl.pool import load_d3, load_safe, safe_paths

    pt, js = safe_paths(path)
    if path.suffix in (".pt", ".json") or (pt.is_file() and js.is_file()):
        algo = load_safe(path, "cpu:0")
    else:
        if not path.is_file():
            raise O2OError(f"{path}: no such policy file")
        if check_sha256(path, required=False) is None:
            if not trust_pickle:
                raise O2OError(
                    f"{path}: no recorded sha256 ({path.name}.sha256); a .d3 is a pickle that "
                    "runs code when loaded: pass --trust-pickle if you trust its source, or use "
                    "the safe format (o2o export ... -o FILE.pt)"
                )
            if warn is not None:
                warn(
                    f"warning: {path} has no recorded sha256; loading the pickle as "
                    "--trust-pickle asks"
                )
        algo = load_d3(path, "cpu:0", required=False)
    check_policy_fits_env(algo, env_id, path)
    env = make_env(env_id, seed)
    try:
        res = evaluate_episodes(algo, env, episodes, seed)
    finally:
        env.close()
    r = np.asarray(res.returns, dtype=float)
    return {
        "episodes": int(r.size),
        "mean": float(r.mean()),
        "sd": float(r.std()),
        "returns": r.tolist(),
    }

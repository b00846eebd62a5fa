""":class:`LoadedDataset`: a d3rlpy replay buffer plus its provenance, and the file vocabulary.

See :mod:`o2o_select.rl.datasets` for how transitions and partial episodes count.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from o2o_select.core.errors import DataWarning, O2OError

if TYPE_CHECKING:  # pragma: no cover
    from d3rlpy.dataset import ReplayBuffer

PROVENANCE_ATTR = "o2o_provenance"
FORMAT_ATTR = "o2o_format"
FORMATS = ("d4rl", "minari", "d3rlpy")


@dataclass
class LoadedDataset:
    """A dataset as a d3rlpy replay buffer plus where it came from.

    Attributes
    ----------
    buffer
        d3rlpy ``ReplayBuffer`` (``InfiniteBuffer``); usable as an ``MDPDataset``.
    provenance
        Metadata (env, kind, seed, SAC snapshots, ...); ``{}`` when unknown.
    path
        File it was loaded from, ``None`` if built in memory.
    format
        ``"d4rl"``, ``"minari"``, ``"d3rlpy"`` or ``"generated"``.
    """

    buffer: ReplayBuffer
    provenance: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    format: str = "generated"

    @property
    def episodes(self) -> Sequence[Any]:
        """The buffer's d3rlpy ``Episode`` objects, in file order."""
        return list(self.buffer.episodes)

    @property
    def n_episodes(self) -> int:
        """Number of episodes (with at least one transition)."""
        return len(self.buffer.episodes)

    @property
    def n_transitions(self) -> int:
        """Number of sampleable ``(s, a, r, s')`` transitions (see module docstring)."""
        return int(self.buffer.transition_count)

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """Shape of one observation."""
        return tuple(int(d) for d in self.buffer.episodes[0].observations.shape[1:])

    @property
    def action_shape(self) -> tuple[int, ...]:
        """Shape of one action."""
        return tuple(int(d) for d in self.buffer.episodes[0].actions.shape[1:])

    @property
    def episode_returns(self) -> np.ndarray:
        """Undiscounted return of every episode (padding rows carry reward 0)."""
        return np.array([float(np.sum(ep.rewards)) for ep in self.buffer.episodes])

    @property
    def partial_episodes(self) -> tuple[int, ...]:
        """Indices of episodes whose return is incomplete (from provenance)."""
        return tuple(int(i) for i in self.provenance.get("partial_episodes", ()))

    def complete_returns(self) -> np.ndarray:
        """Returns of the complete episodes; all returns if every episode is partial."""
        rets = self.episode_returns
        keep = np.ones(len(rets), dtype=bool)
        idx = [i for i in self.partial_episodes if 0 <= i < len(rets)]
        keep[idx] = False
        return rets[keep] if keep.any() else rets

    def return_stats(self) -> dict[str, float]:
        """``mean``, ``std`` (population), ``min``, ``max`` of complete-episode returns."""
        r = self.complete_returns()
        return {
            "mean": float(r.mean()),
            "std": float(r.std()),
            "min": float(r.min()),
            "max": float(r.max()),
        }

    @property
    def behavior_value(self) -> float:
        """``v_B``: mean undiscounted return of the dataset's (complete) episodes."""
        return float(self.complete_returns().mean())

    @property
    def initial_observations(self) -> np.ndarray:
        """First observation of each episode whose start was not cut, stacked."""
        cut = {int(i) for i in self.provenance.get("cut_start_episodes", ())}
        eps = self.buffer.episodes
        obs = [ep.observations[0] for i, ep in enumerate(eps) if i not in cut]
        if not obs:  # every start cut: fall back to all first observations
            obs = [ep.observations[0] for ep in eps]
        return np.stack(obs).astype(np.float32)

    def info(self) -> dict[str, Any]:
        """Summary as a JSON-ready dict (what ``o2o dataset info --json`` prints)."""
        return {
            "path": str(self.path) if self.path is not None else None,
            "format": self.format,
            "episodes": self.n_episodes,
            "partial_episodes": len(self.partial_episodes),
            "transitions": self.n_transitions,
            "returns": self.return_stats(),
            "behavior_value": self.behavior_value,
            "observation_shape": list(self.observation_shape),
            "action_shape": list(self.action_shape),
            "provenance": self.provenance,
        }

    def check_env(self, env_id: str) -> None:
        """Raise :class:`O2OError` unless shapes match ``env_id``; warn on out-of-bound actions."""
        from o2o_select.rl.envs import make_env

        env = make_env(env_id)
        try:
            obs_shape = tuple(int(d) for d in env.observation_space.shape)
            act_shape = tuple(int(d) for d in env.action_space.shape)
            low, high = env.action_space.low, env.action_space.high
        finally:
            env.close()
        where = self.path if self.path is not None else "dataset"
        if self.observation_shape != obs_shape:
            raise O2OError(
                f"{where}: observation shape {self.observation_shape} does not match "
                f"{env_id}'s observation shape {obs_shape}"
            )
        if self.action_shape != act_shape:
            raise O2OError(
                f"{where}: action shape {self.action_shape} does not match "
                f"{env_id}'s action shape {act_shape}"
            )
        acts = np.concatenate([ep.actions for ep in self.buffer.episodes])
        tol = 1e-4 * np.maximum(1.0, np.abs(high - low))
        if np.any(acts < low - tol) or np.any(acts > high + tol):
            warnings.warn(
                f"{where}: actions in [{acts.min():.3g}, {acts.max():.3g}] leave "
                f"{env_id}'s action bounds [{low.min():.3g}, {high.max():.3g}]",
                DataWarning,
                stacklevel=2,
            )

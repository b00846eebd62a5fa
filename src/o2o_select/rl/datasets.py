"""Offline datasets: load D4RL / Minari / d3rlpy files, save D4RL-format HDF5, make new ones.

Every loader returns a :class:`LoadedDataset` wrapping a d3rlpy ``ReplayBuffer``
(an ``InfiniteBuffer`` of ``Episode`` objects) plus the file's provenance.

Transition counting
-------------------
``n_transitions`` is always ``ReplayBuffer.transition_count``: the number of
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

Partial episodes
----------------
Generated datasets stop collecting after exactly ``n`` steps, so their last
episode is usually cut short.  Its index is stored in the provenance key
``partial_episodes``; :attr:`LoadedDataset.behavior_value` and
:meth:`LoadedDataset.return_stats` skip such episodes (unless every episode is
partial) because a cut episode's return is not an episode return.  Episodes
whose *start* was cut (``cut_start_episodes``; the FIFO window of
``medium-replay``) are also left out of :attr:`LoadedDataset.initial_observations`.
Foreign files without this provenance count every episode.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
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
KINDS = ("random", "medium", "medium-replay", "medium-expert", "expert")
D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
MINARI_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")
_EPISODE_GROUP = re.compile(r"^episode_(\d+)$")


def import_d3rlpy() -> Any:
    """Import d3rlpy quietly and lower its structlog output to errors only.

    d3rlpy imports the legacy ``gym`` package, which prints a deprecation
    banner on stderr; that would pollute every CLI command's output.
    """
    with contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy
    import logging

    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    return d3rlpy


def action_scaler_for(env_or_space: Any) -> Any:
    """A ``MinMaxActionScaler`` for an env (or its ``Box`` action space), or ``None``.

    d3rlpy's policies emit actions in [-1, 1]; envs with other bounds (Pendulum:
    ±2) need the scaler so that ``predict``/``sample_action`` return env units.

    Raises
    ------
    O2OError
        If a bound is infinite (no squashing policy can cover it).
    """
    space = getattr(env_or_space, "action_space", env_or_space)
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise O2OError(f"action space {space} has infinite bounds; a bounded Box is needed")
    if np.allclose(low, -1.0) and np.allclose(high, 1.0):
        return None
    d3rlpy = import_d3rlpy()
    return d3rlpy.preprocessing.MinMaxActionScaler(
        minimum=low.astype(np.float32), maximum=high.astype(np.float32)
    )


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


# --------------------------------------------------------------------------- build


def _check_finite(src: str, key: str, arr: np.ndarray) -> None:
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise O2OError(f"{src}: key {key!r} holds {bad} NaN/inf value(s)")


def _as_2d(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    """Rows of observations/actions as float32 (at least 2-D)."""
    if arr.ndim < 2:
        raise O2OError(f"{src}: key {key!r} has shape {arr.shape}; expected (rows, dim)")
    return np.asarray(arr, dtype=np.float32)


def _as_flags(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise O2OError(f"{src}: key {key!r} has shape {a.shape}; expected (rows,)")
    return a.astype(bool)


def _as_rewards(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float32)
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise O2OError(f"{src}: key {key!r} has shape {a.shape}; expected (rows,)")
    return a


def _episode(
    obs: np.ndarray, act: np.ndarray, rew: np.ndarray, terminated: bool, final_obs: Any
) -> Any:
    """A d3rlpy ``Episode``; a non-terminal one gets its final next-obs as a padding row."""
    from d3rlpy.dataset import Episode

    r = rew.reshape(-1, 1).astype(np.float32)
    if not terminated and final_obs is not None:
        # The padding row's action is a copy (not 0) so action scalers fitted on
        # episodes see no value that the data lacks; reward 0 keeps returns and
        # CalQL's returns-to-go exact.
        obs = np.vstack([obs, np.asarray(final_obs, np.float32)[None]])
        act = np.vstack([act, act[-1:]])
        r = np.vstack([r, np.zeros((1, 1), np.float32)])
    return Episode(observations=obs, actions=act, rewards=r, terminated=bool(terminated))


def _finish(
    episodes: list[Any],
    partial: Sequence[bool],
    cut_start: Sequence[bool],
    provenance: Mapping[str, Any] | None,
    src: str,
    path: Path | None,
    fmt: str,
) -> LoadedDataset:
    """Drop 0-transition episodes (d3rlpy's buffer would drop them silently, shifting indices)."""
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer

    keep = [i for i, ep in enumerate(episodes) if ep.transition_count > 0]
    if not keep:
        raise O2OError(f"{src}: no transitions (0 usable episodes)")
    prov = dict(provenance or {})
    if any(partial) or any(cut_start) or "partial_episodes" in prov:
        new = {old: j for j, old in enumerate(keep)}
        prov["partial_episodes"] = [new[i] for i in keep if partial[i]]
        prov["cut_start_episodes"] = [new[i] for i in keep if cut_start[i]]
    buf = ReplayBuffer(InfiniteBuffer(), episodes=[episodes[i] for i in keep])
    return LoadedDataset(buffer=buf, provenance=prov, path=path, format=fmt)


def dataset_from_arrays(
    observations: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminals: np.ndarray,
    timeouts: np.ndarray,
    next_observations: np.ndarray | None = None,
    *,
    provenance: Mapping[str, Any] | None = None,
    partial: Sequence[int] = (),
    cut_start: Sequence[int] = (),
    source: str = "<arrays>",
    path: Path | None = None,
    fmt: str = "generated",
) -> LoadedDataset:
    """Build a dataset from flat D4RL-style arrays (one row per environment step).

    Episodes end at rows with ``terminals`` or ``timeouts`` set (``terminals``
    wins when both are set); rows after the last flag form a final, cut
    episode.  With ``next_observations`` every row is a transition.

    Parameters
    ----------
    partial, cut_start
        Row-episode indices (before dropping empty ones) whose return is
        incomplete / whose first observation is not an initial state.
    source
        Name used in error messages (the file path).

    Raises
    ------
    O2OError
        Empty data, NaN/inf (naming the key), mismatched lengths, no flags.
    """
    src = source
    obs = _as_2d(src, "observations", np.asarray(observations))
    act = _as_2d(src, "actions", np.asarray(actions))
    rew = _as_rewards(src, "rewards", np.asarray(rewards))
    term = _as_flags(src, "terminals", np.asarray(terminals))
    tout = _as_flags(src, "timeouts", np.asarray(timeouts))
    nxt = None
    if next_observations is not None:
        nxt = _as_2d(src, "next_observations", np.asarray(next_observations))
    n = obs.shape[0]
    if n == 0:
        raise O2OError(f"{src}: no transitions (key 'observations' has 0 rows)")
    arrays = {"observations": obs, "actions": act, "rewards": rew, "terminals": term}
    arrays["timeouts"] = tout
    if nxt is not None:
        arrays["next_observations"] = nxt
    for key, arr in arrays.items():
        if arr.shape[0] != n:
            raise O2OError(
                f"{src}: key {key!r} has {arr.shape[0]} rows but 'observations' has {n}"
            )
        _check_finite(src, key, arr)
    if nxt is not None and nxt.shape[1:] != obs.shape[1:]:
        raise O2OError(
            f"{src}: key 'next_observations' has shape {nxt.shape[1:]} per row, "
            f"'observations' {obs.shape[1:]}"
        )
    ends = np.flatnonzero(term | tout)
    if ends.size == 0:
        raise O2OError(f"{src}: no episode boundary: 'terminals' and 'timeouts' are all 0")
    if ends[-1] != n - 1:
        ends = np.append(ends, n - 1)  # trailing rows: a cut, non-terminal episode
    episodes, part, cut = [], [], []
    start = 0
    partial_set, cut_set = set(partial), set(cut_start)
    for i, e in enumerate(ends):
        sl = slice(start, e + 1)
        done = bool(term[e])
        final = nxt[e] if (nxt is not None and not done) else None
        episodes.append(_episode(obs[sl], act[sl], rew[sl], done, final))
        trailing = not (term[e] or tout[e])
        part.append(i in partial_set or trailing)
        cut.append(i in cut_set)
        start = int(e) + 1
    return _finish(episodes, part, cut, provenance, src, path, fmt)


# --------------------------------------------------------------------------- load


def _read_provenance(src: str, attrs: Any) -> dict[str, Any]:
    raw = attrs.get(PROVENANCE_ATTR)
    if raw is None:
        return {}
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8")
    try:
        prov = json.loads(str(raw))
    except json.JSONDecodeError as e:
        raise O2OError(f"{src}: attribute {PROVENANCE_ATTR!r} is not valid JSON ({e})") from None
    except RecursionError:
        raise O2OError(f"{src}: attribute {PROVENANCE_ATTR!r} is nested too deeply") from None
    if not isinstance(prov, dict):
        raise O2OError(f"{src}: attribute {PROVENANCE_ATTR!r} is not a JSON object")
    for key in ("partial_episodes", "cut_start_episodes"):
        v = prov.get(key, [])
        if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0
                                              for i in v):
            raise O2OError(f"{src}: provenance {key} must be a list of episode indices (integers >= 0), "
                           f"got {str(v)[:60]}")
    return prov


def max_dataset_bytes() -> int:
    """The most bytes one dataset array may declare: a quarter of physical memory.

    Checked against the HDF5 header *before* reading, so a tiny file that
    declares 10^11 rows is refused instead of exhausting memory.
    """
    try:
        phys = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        phys = 16 << 30
    return max(1 << 30, phys // 4)


def _dataset(src: str, h5: Any, key: str) -> np.ndarray:
    import h5py

    if key not in h5:
        raise O2OError(f"{src}: missing key {key!r}")
    obj = h5[key]
    if not isinstance(obj, h5py.Dataset):
        raise O2OError(f"{src}: key {key!r} is a group, not an array (only Box spaces are supported)")
    declared = int(np.prod(obj.shape, dtype=np.float64) * obj.dtype.itemsize) if obj.shape else obj.dtype.itemsize
    if declared > max_dataset_bytes():
        raise O2OError(f"{src}: key {key!r} declares shape {tuple(obj.shape)} ({declared / 2**30:.1f} GiB), "
                       f"more than this machine can load ({max_dataset_bytes() / 2**30:.1f} GiB per array)")
    return np.asarray(obj[()])


def _load_d4rl(src: str, h5: Any, path: Path) -> LoadedDataset:
    arrs = {k: _dataset(src, h5, k) for k in D4RL_KEYS}
    nxt = _dataset(src, h5, "next_observations") if "next_observations" in h5 else None
    prov = _read_provenance(src, h5.attrs)
    return dataset_from_arrays(
        arrs["observations"], arrs["actions"], arrs["rewards"], arrs["terminals"],
        arrs["timeouts"], nxt, provenance=prov,
        partial=prov.get("partial_episodes", ()), cut_start=prov.get("cut_start_episodes", ()),
        source=src, path=path, fmt="d4rl",
    )  # fmt: skip


def _load_minari(src: str, h5: Any, path: Path) -> LoadedDataset:
    names = sorted(
        (k for k in h5 if _EPISODE_GROUP.match(k)), key=lambda s: int(s.split("_")[1])
    )
    prov = _read_provenance(src, h5.attrs)
    p_set = set(prov.get("partial_episodes", ()))
    c_set = set(prov.get("cut_start_episodes", ()))
    episodes, part, cut = [], [], []
    any_flag = False
    for i, name in enumerate(names):
        g = h5[name]
        a = {k: _dataset(src, g, k) for k in MINARI_KEYS}
        key = {k: f"{name}/{k}" for k in MINARI_KEYS}
        obs = _as_2d(src, key["observations"], a["observations"])
        act = _as_2d(src, key["actions"], a["actions"])
        rew = _as_rewards(src, key["rewards"], a["rewards"])
        term = _as_flags(src, key["terminations"], a["terminations"])
        trunc = _as_flags(src, key["truncations"], a["truncations"])
        n = act.shape[0]
        if n == 0:
            raise O2OError(f"{src}: {name} has no steps (key {key['actions']!r} is empty)")
        if obs.shape[0] != n + 1:
            raise O2OError(
                f"{src}: key {key['observations']!r} has {obs.shape[0]} rows; "
                f"expected {n + 1} (actions + 1)"
            )
        for k, arr in (("rewards", rew), ("terminations", term), ("truncations", trunc)):
            if arr.shape[0] != n:
                raise O2OError(f"{src}: key {key[k]!r} has {arr.shape[0]} rows; expected {n}")
        for k, arr in (("observations", obs), ("actions", act), ("rewards", rew)):
            _check_finite(src, key[k], arr)
        done = bool(term[-1])
        any_flag = any_flag or done or bool(trunc[-1])
        episodes.append(_episode(obs[:-1], act, rew, done, None if done else obs[-1]))
        part.append(i in p_set or not (done or bool(trunc[-1])))
        cut.append(i in c_set)
    if not episodes:
        raise O2OError(f"{src}: no transitions (0 'episode_*' groups)")
    if not any_flag:
        raise O2OError(f"{src}: no episode ends: 'terminations' and 'truncations' are all 0")
    return _finish(episodes, part, cut, prov, src, path, "minari")


def _load_d3rlpy(src: str, h5: Any, path: Path) -> LoadedDataset:
    cols = [c.decode() if isinstance(c, bytes) else str(c) for c in _dataset(src, h5, "columns")]
    for need in ("observations", "actions", "rewards", "terminated"):
        if need not in cols:
            raise O2OError(f"{src}: d3rlpy dump lacks column {need!r}")
    n_eps = int(_dataset(src, h5, "num_episodes"))
    prov = _read_provenance(src, h5.attrs)
    p_set = set(prov.get("partial_episodes", ()))
    c_set = set(prov.get("cut_start_episodes", ()))
    if n_eps == 0:
        raise O2OError(f"{src}: no transitions (num_episodes is 0)")
    episodes, part, cut = [], [], []
    for i in range(n_eps):
        if f"observations_{i}" not in h5 and f"observations_{i}_0" in h5:
            raise O2OError(f"{src}: tuple observations (key 'observations_{i}_0') are not supported")
        obs = _as_2d(src, f"observations_{i}", _dataset(src, h5, f"observations_{i}"))
        act = _as_2d(src, f"actions_{i}", _dataset(src, h5, f"actions_{i}"))
        rew = _as_rewards(src, f"rewards_{i}", _dataset(src, h5, f"rewards_{i}"))
        done = bool(np.asarray(_dataset(src, h5, f"terminated_{i}")).reshape(-1)[0])
        for k, arr in ((f"actions_{i}", act), (f"rewards_{i}", rew)):
            if arr.shape[0] != obs.shape[0]:
                raise O2OError(
                    f"{src}: key {k!r} has {arr.shape[0]} rows but "
                    f"'observations_{i}' has {obs.shape[0]}"
                )
        for k, arr in ((f"observations_{i}", obs), (f"actions_{i}", act), (f"rewards_{i}", rew)):
            _check_finite(src, k, arr)
        if obs.shape[0] == 0:
            continue
        episodes.append(_episode(obs, act, rew, done, None))
        part.append(i in p_set)
        cut.append(i in c_set)
    if not episodes:
        raise O2OError(f"{src}: no transitions (every episode is empty)")
    return _finish(episodes, part, cut, prov, src, path, "d3rlpy")


def _resolve(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if p.is_dir():  # a Minari dataset folder: <id>/data/main_data.hdf5
        for cand in (p / "data" / "main_data.hdf5", p / "main_data.hdf5"):
            if cand.is_file():
                return cand
        raise O2OError(f"{p}: is a folder without data/main_data.hdf5")
    if not p.exists():
        raise O2OError(f"{p}: no such dataset file")
    return p


def detect_format(h5: Any) -> str | None:
    """``"d4rl"``, ``"minari"``, ``"d3rlpy"`` or ``None`` for an open ``h5py.File``."""
    keys = set(h5.keys())
    if "observations" in keys and "actions" in keys:
        return "d4rl"
    if {"columns", "num_episodes", "version"} <= keys:
        return "d3rlpy"
    if any(_EPISODE_GROUP.match(k) for k in keys):
        return "minari"
    return None


def load_dataset(path: str | os.PathLike[str], env_id: str | None = None) -> LoadedDataset:
    """Load an offline dataset file; the format is detected from its layout.

    Parameters
    ----------
    path
        HDF5 file in D4RL (flat keys), Minari (``episode_i`` groups; a Minari
        dataset folder also works) or d3rlpy ``ReplayBuffer.dump`` layout.
    env_id
        If given, observation and action shapes must match this env.

    Raises
    ------
    O2OError
        Missing/unreadable file, unknown layout, empty data, missing key,
        NaN/inf, mismatched lengths, no episode flags, shape mismatch.
    """
    import h5py

    import_d3rlpy()
    p = _resolve(path)
    src = str(p)
    try:
        h5 = h5py.File(p, "r")
    except OSError as e:
        raise O2OError(f"{src}: not a readable HDF5 file ({e})") from None
    with h5:
        fmt = detect_format(h5)
        if fmt is None:
            found = ", ".join(sorted(h5.keys())[:8]) or "nothing"
            raise O2OError(
                f"{src}: unknown layout (found {found}); expected D4RL keys "
                f"{', '.join(D4RL_KEYS)}, Minari 'episode_i' groups or a d3rlpy dump"
            )
        loader = {"d4rl": _load_d4rl, "minari": _load_minari, "d3rlpy": _load_d3rlpy}[fmt]
        ds = loader(src, h5, p)
    if env_id is not None:
        ds.check_env(env_id)
    return ds


# --------------------------------------------------------------------------- save


def _json_ready(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, np.ndarray):
        return _json_ready(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def to_flat_arrays(ds: LoadedDataset) -> dict[str, np.ndarray]:
    """D4RL-style flat arrays, one row per transition (plus ``next_observations``).

    A non-terminal episode's last observation row becomes the last row's next
    observation; the reward of a timed-out episode's final row is lost if that
    row had no known next observation (it was no transition either).
    """
    obs, act, rew, nxt, term, tout = [], [], [], [], [], []
    for ep in ds.buffer.episodes:
        t = int(ep.transition_count)
        o = np.asarray(ep.observations, np.float32)
        obs.append(o[:t])
        act.append(np.asarray(ep.actions, np.float32)[:t])
        rew.append(np.asarray(ep.rewards, np.float32).reshape(-1)[:t])
        if ep.terminated:
            # The terminal next-obs is never used (no bootstrap); repeat the last one.
            nxt.append(np.vstack([o[1:t], o[t - 1 : t]]))
        else:
            nxt.append(o[1 : t + 1])
        f = np.zeros(t, dtype=bool)
        f[-1] = True
        term.append(f if ep.terminated else np.zeros(t, dtype=bool))
        tout.append(np.zeros(t, dtype=bool) if ep.terminated else f)
    return {
        "observations": np.concatenate(obs),
        "actions": np.concatenate(act),
        "rewards": np.concatenate(rew),
        "terminals": np.concatenate(term),
        "timeouts": np.concatenate(tout),
        "next_observations": np.concatenate(nxt),
    }


def save_dataset(
    ds: LoadedDataset, path: str | os.PathLike[str], *, overwrite: bool = False
) -> Path:
    """Write ``ds`` as D4RL-format HDF5 (flat keys, ``next_observations``, provenance attr).

    The file is written to a temporary name and renamed, so an interrupted
    save leaves no half-written dataset.

    Raises
    ------
    O2OError
        If ``path`` exists and ``overwrite`` is false.
    """
    import h5py

    p = Path(path)
    if p.exists() and not overwrite:
        raise O2OError(f"{p}: file exists (use --force / overwrite=True to replace it)")
    if not p.parent.exists():
        raise O2OError(f"{p}: folder {p.parent} does not exist")
    arrays = to_flat_arrays(ds)
    from o2o_select.core.fsutil import atomic_path

    with atomic_path(p) as tmp, h5py.File(tmp, "w") as h5:
        for key, arr in arrays.items():
            h5.create_dataset(key, data=arr, compression="gzip", compression_opts=4)
        h5.attrs[FORMAT_ATTR] = "d4rl"
        h5.attrs[PROVENANCE_ATTR] = json.dumps(_json_ready(ds.provenance), sort_keys=True)
    return p


# --------------------------------------------------------------------------- make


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

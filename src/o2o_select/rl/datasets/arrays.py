"""A :class:`~o2o_select.rl.datasets.model.LoadedDataset` from flat D4RL-style arrays, checked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.rl.datasets.model import LoadedDataset


def check_finite(src: str, key: str, arr: np.ndarray) -> None:
    """Refuse NaN/inf in a float array.

    Raises
    ------
    O2OError
        Naming ``src``, ``key`` and how many values are not finite.
    """
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise O2OError(f"{src}: key {key!r} holds {bad} NaN/inf value(s)")


def check_real(src: str, key: str, arr: Any) -> np.ndarray:
    """``arr`` as an array of real numbers (or flags), else refused.

    Casting complex values to float would drop their imaginary parts with only a
    ``ComplexWarning``; strings and objects cannot be cast at all.

    Raises
    ------
    O2OError
        Naming ``src``, ``key`` and the dtype.
    """
    a = np.asarray(arr)
    if a.dtype.kind not in "biuf":
        raise O2OError(f"{src}: key {key!r} holds {a.dtype} values; expected real numbers")
    return a


def as_2d(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    """Rows of observations/actions as float32 (at least 2-D)."""
    arr = check_real(src, key, arr)
    if arr.ndim < 2:
        raise O2OError(f"{src}: key {key!r} has shape {arr.shape}; expected (rows, dim)")
    return np.asarray(arr, dtype=np.float32)


def as_flags(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    """Episode-end flags as a 1-D bool array (a ``(rows, 1)`` column is flattened).

    Raises
    ------
    O2OError
        If the array is not one flag per row.
    """
    a = check_real(src, key, arr)
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise O2OError(f"{src}: key {key!r} has shape {a.shape}; expected (rows,)")
    return a.astype(bool)


def as_rewards(src: str, key: str, arr: np.ndarray) -> np.ndarray:
    """Rewards as a 1-D float32 array (a ``(rows, 1)`` column is flattened).

    Raises
    ------
    O2OError
        If the array is not one reward per row.
    """
    a = np.asarray(check_real(src, key, arr), dtype=np.float32)
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise O2OError(f"{src}: key {key!r} has shape {a.shape}; expected (rows,)")
    return a


def make_episode(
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


def finish_dataset(
    episodes: list[Any],
    partial: Sequence[bool],
    cut_start: Sequence[bool],
    provenance: Mapping[str, Any] | None,
    src: str,
    path: Path | None,
    fmt: str,
) -> LoadedDataset:
    """The :class:`LoadedDataset` of ``episodes``, 0-transition ones dropped, flags renumbered.

    d3rlpy's buffer would drop empty episodes silently, shifting the indices of
    ``partial_episodes`` / ``cut_start_episodes`` in the provenance.

    Raises
    ------
    O2OError
        If no episode has a transition.
    """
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
    obs = as_2d(src, "observations", np.asarray(observations))
    act = as_2d(src, "actions", np.asarray(actions))
    rew = as_rewards(src, "rewards", np.asarray(rewards))
    term = as_flags(src, "terminals", np.asarray(terminals))
    tout = as_flags(src, "timeouts", np.asarray(timeouts))
    nxt = None
    if next_observations is not None:
        nxt = as_2d(src, "next_observations", np.asarray(next_observations))
    n = obs.shape[0]
    if n == 0:
        raise O2OError(f"{src}: no transitions (key 'observations' has 0 rows)")
    arrays = {"observations": obs, "actions": act, "rewards": rew, "terminals": term}
    arrays["timeouts"] = tout
    if nxt is not None:
        arrays["next_observations"] = nxt
    for key, arr in arrays.items():
        if arr.shape[0] != n:
            raise O2OError(f"{src}: key {key!r} has {arr.shape[0]} rows but 'observations' has {n}")
        check_finite(src, key, arr)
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
        episodes.append(make_episode(obs[sl], act[sl], rew[sl], done, final))
        trailing = not (term[e] or tout[e])
        part.append(i in partial_set or trailing)
        cut.append(i in cut_set)
        start = int(e) + 1
    return finish_dataset(episodes, part, cut, provenance, src, path, fmt)

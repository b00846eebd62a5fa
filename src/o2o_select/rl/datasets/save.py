"""Writing a dataset as D4RL-format HDF5 (flat keys, ``next_observations``, provenance)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.rl.datasets.model import FORMAT_ATTR, PROVENANCE_ATTR, LoadedDataset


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

"""Reading offline datasets: D4RL, Minari and d3rlpy HDF5 layouts, detected from the file."""

from __future__ import annotations

import contextvars
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import check_regular_file
from o2o_select.rl.datasets.arrays import (
    as_2d,
    as_flags,
    as_rewards,
    check_finite,
    dataset_from_arrays,
    finish_dataset,
    make_episode,
)
from o2o_select.rl.datasets.d3 import import_d3rlpy
from o2o_select.rl.datasets.model import PROVENANCE_ATTR, LoadedDataset

D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
MINARI_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")
_EPISODE_GROUP = re.compile(r"^episode_(\d+)$")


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
        if not isinstance(v, list) or not all(is_int(i, 0) for i in v):
            raise O2OError(
                f"{src}: provenance {key} must be a list of episode indices (integers >= 0), "
                f"got {str(v)[:60]}"
            )
    # Every other key a run reads, checked here (before any work) so that a bad one
    # is refused by ``o2o dataset info`` too, not after the whole offline stage.
    rv = prov.get("random_value")
    if rv is not None and (
        isinstance(rv, bool) or not isinstance(rv, int | float) or not math.isfinite(rv)
    ):
        raise O2OError(
            f"{src}: provenance random_value must be a finite number (a uniform-random "
            f"policy's mean return), got {str(rv)[:60]}"
        )
    for key, kind in (("kind", str), ("env", str), ("sac", dict)):
        if key in prov and not isinstance(prov[key], kind):
            raise O2OError(
                f"{src}: provenance {key} must be a {'string' if kind is str else 'JSON object'}, "
                f"got {str(prov[key])[:60]}"
            )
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
        raise O2OError(
            f"{src}: key {key!r} is a group, not an array (only Box spaces are supported)"
        )
    declared = (
        int(np.prod(obj.shape, dtype=np.float64) * obj.dtype.itemsize)
        if obj.shape
        else obj.dtype.itemsize
    )
    limit = max_dataset_bytes()
    if declared > limit:
        raise O2OError(
            f"{src}: key {key!r} declares shape {tuple(obj.shape)} ({declared / 2**30:.1f} GiB), "
            f"more than this machine can load ({limit / 2**30:.1f} GiB per array)"
        )
    read = _READ_BYTES.get()
    if read is not None:  # inside load_dataset: the arrays read together count too
        read[0] += declared
        if read[0] > limit:
            raise O2OError(
                f"{src}: its arrays up to key {key!r} declare {read[0] / 2**30:.1f} GiB together, "
                f"more than this machine can load ({limit / 2**30:.1f} GiB per dataset)"
            )
    return np.asarray(obj[()])


#: Bytes the arrays read so far by the current :func:`load_dataset` declare (a
#: one-item list), so six arrays each under the limit cannot exhaust memory together.
_READ_BYTES: contextvars.ContextVar[list[int] | None] = contextvars.ContextVar(
    "_READ_BYTES", default=None
)


def _scalar_count(src: str, key: str, arr: np.ndarray) -> int:
    """The non-negative integer held by the one-element array ``arr``, else a one-line refusal."""
    flat = np.asarray(arr).reshape(-1)
    v = flat[0].item() if flat.size == 1 and flat.dtype.kind in "iub" else None
    if v is None or not is_int(v, 0):
        shown = np.array2string(flat[:4], threshold=4) if flat.size else "[]"
        raise O2OError(f"{src}: key {key!r} must hold one non-negative integer, got {shown}")
    return int(v)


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
    names = sorted((k for k in h5 if _EPISODE_GROUP.match(k)), key=lambda s: int(s.split("_")[1]))
    prov = _read_provenance(src, h5.attrs)
    p_set = set(prov.get("partial_episodes", ()))
    c_set = set(prov.get("cut_start_episodes", ()))
    episodes, part, cut = [], [], []
    any_flag = False
    for i, name in enumerate(names):
        g = h5[name]
        a = {k: _dataset(src, g, k) for k in MINARI_KEYS}
        key = {k: f"{name}/{k}" for k in MINARI_KEYS}
        obs = as_2d(src, key["observations"], a["observations"])
        act = as_2d(src, key["actions"], a["actions"])
        rew = as_rewards(src, key["rewards"], a["rewards"])
        term = as_flags(src, key["terminations"], a["terminations"])
        trunc = as_flags(src, key["truncations"], a["truncations"])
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
            check_finite(src, key[k], arr)
        done = bool(term[-1])
        any_flag = any_flag or done or bool(trunc[-1])
        episodes.append(make_episode(obs[:-1], act, rew, done, None if done else obs[-1]))
        part.append(i in p_set or not (done or bool(trunc[-1])))
        cut.append(i in c_set)
    if not episodes:
        raise O2OError(f"{src}: no transitions (0 'episode_*' groups)")
    if not any_flag:
        raise O2OError(f"{src}: no episode ends: 'terminations' and 'truncations' are all 0")
    return finish_dataset(episodes, part, cut, prov, src, path, "minari")


def _load_d3rlpy(src: str, h5: Any, path: Path) -> LoadedDataset:
    cols = [c.decode() if isinstance(c, bytes) else str(c) for c in _dataset(src, h5, "columns")]
    for need in ("observations", "actions", "rewards", "terminated"):
        if need not in cols:
            raise O2OError(f"{src}: d3rlpy dump lacks column {need!r}")
    n_eps = _scalar_count(src, "num_episodes", _dataset(src, h5, "num_episodes"))
    prov = _read_provenance(src, h5.attrs)
    p_set = set(prov.get("partial_episodes", ()))
    c_set = set(prov.get("cut_start_episodes", ()))
    if n_eps == 0:
        raise O2OError(f"{src}: no transitions (num_episodes is 0)")
    episodes, part, cut = [], [], []
    for i in range(n_eps):
        if f"observations_{i}" not in h5 and f"observations_{i}_0" in h5:
            raise O2OError(
                f"{src}: tuple observations (key 'observations_{i}_0') are not supported"
            )
        obs = as_2d(src, f"observations_{i}", _dataset(src, h5, f"observations_{i}"))
        act = as_2d(src, f"actions_{i}", _dataset(src, h5, f"actions_{i}"))
        rew = as_rewards(src, f"rewards_{i}", _dataset(src, h5, f"rewards_{i}"))
        term = np.asarray(_dataset(src, h5, f"terminated_{i}")).reshape(-1)
        if term.size != 1 or term.dtype.kind not in "iubf" or term[0] not in (0, 1):
            shown = np.array2string(term[:4], threshold=4) if term.size else "[] (empty)"
            raise O2OError(f"{src}: key 'terminated_{i}' must hold one flag (0 or 1), got {shown}")
        done = bool(term[0])
        for k, arr in ((f"actions_{i}", act), (f"rewards_{i}", rew)):
            if arr.shape[0] != obs.shape[0]:
                raise O2OError(
                    f"{src}: key {k!r} has {arr.shape[0]} rows but "
                    f"'observations_{i}' has {obs.shape[0]}"
                )
        for k, arr in ((f"observations_{i}", obs), (f"actions_{i}", act), (f"rewards_{i}", rew)):
            check_finite(src, k, arr)
        if obs.shape[0] == 0:
            continue
        episodes.append(make_episode(obs, act, rew, done, None))
        part.append(i in p_set)
        cut.append(i in c_set)
    if not episodes:
        raise O2OError(f"{src}: no transitions (every episode is empty)")
    return finish_dataset(episodes, part, cut, prov, src, path, "d3rlpy")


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
    import_d3rlpy()
    p = check_regular_file(_resolve(path), "dataset")  # h5py would block on a FIFO
    token = _READ_BYTES.set([0])
    try:
        return _load_checked(p, env_id)
    finally:
        _READ_BYTES.reset(token)


def _load_checked(p: Path, env_id: str | None) -> LoadedDataset:
    import h5py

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

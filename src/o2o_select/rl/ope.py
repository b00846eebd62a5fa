"""Off-policy estimates of pretrained candidates: FQE and the candidate's own critic.

Only the *order* of the estimates is used (to rank candidates before going
online).  Results are cached in ``out_dir/<name>/ope.json``; the FQE model
itself is not kept, since d3rlpy cannot reload FQE ``.d3`` files (issue #407).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.checks import check_positive_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.rl.pool import (
    PRETRAINED,
    candidate_dir,
    dataset_fingerprint,
    fit_exactly,
    load_d3,
    load_dataset_arg,
    quiet_d3rlpy,
)

OPE_FILE = "ope.json"


def behavior_value(dataset: Any) -> float:
    """``v_B``: mean undiscounted return of the dataset's episodes.

    Raises
    ------
    O2OError
        If the dataset has no episodes.
    """
    eps = load_dataset_arg(dataset).episodes
    if not eps:
        raise O2OError("the dataset has no episodes; cannot estimate the behavior value")
    return float(np.mean([float(np.sum(e.rewards)) for e in eps]))


def initial_observations(dataset: Any) -> np.ndarray:
    """First observation of every episode, stacked (float32)."""
    eps = load_dataset_arg(dataset).episodes
    return np.stack([np.asarray(e.observations[0], dtype=np.float32) for e in eps])


def critic_estimate(algo: Any, s0: np.ndarray) -> float:
    """Mean ``Q(s0, pi(s0))`` by the candidate's own critic."""
    return float(np.mean(algo.predict_value(s0, algo.predict(s0))))


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file (identifies a checkpoint in caches)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def estimate_ope(
    algo_or_path: Any,
    dataset: Any,
    n_steps: int,
    seed: int,
    *,
    fqe_hidden: Sequence[int] = (256, 256),
    batch_size: int = 100,
    learning_rate: float = 1e-4,
    ope_path: str | Path | None = None,
    cache: bool = True,
    device: str = "cpu:0",
    progress: bool = False,
) -> dict[str, Any]:
    """FQE and critic estimates of a pretrained policy's initial-state value.

    Parameters
    ----------
    algo_or_path
        A built d3rlpy algorithm or the path of its ``.d3`` checkpoint.
    dataset
        The offline dataset (or the path of a ``ReplayBuffer.dump``).
    n_steps
        FQE gradient steps.
    ope_path
        Cache file; defaults to ``ope.json`` beside a checkpoint path.  A
        cached result is reused when steps, seed, FQE settings, dataset and
        (for paths) the checkpoint's hash all match.

    Returns
    -------
    dict
        ``fqe`` (mean FQE ``Q(s0, pi(s0))`` over the episodes' first
        observations), ``critic`` (the same by the candidate's own critic),
        plus the settings used, ``n_initial_states`` and ``wall_s``.
    """
    quiet_d3rlpy()
    import d3rlpy

    check_positive_int(n_steps, "FQE steps")
    ds = load_dataset_arg(dataset)
    ckpt, out = _checkpoint_and_cache_file(algo_or_path, ope_path)
    hidden = [int(h) for h in fqe_hidden]
    settings: dict[str, Any] = {
        "n_steps": n_steps,
        "seed": int(seed),
        "fqe_hidden": hidden,
        "batch_size": int(batch_size),
        "learning_rate": float(learning_rate),
        "dataset": dataset_fingerprint(ds),
        "checkpoint_sha256": file_sha256(ckpt) if ckpt is not None else None,
    }
    if cache and out is not None:
        cached = _cached_result(out, settings)
        if cached is not None:
            return cached

    t0 = time.perf_counter()
    algo = load_d3(ckpt, device, required=True) if ckpt is not None else algo_or_path
    if getattr(algo, "impl", None) is None:
        raise O2OError("estimate_ope needs a built (trained or loaded) algorithm")
    s0 = initial_observations(ds)
    fqe_v = _fqe_value(algo, ds, s0, n_steps, seed, hidden, int(batch_size), float(learning_rate),
                       device, progress)  # fmt: skip
    result = {
        "fqe": fqe_v,
        "critic": critic_estimate(algo, s0),
        "n_initial_states": int(len(s0)),
        "wall_s": round(time.perf_counter() - t0, 3),
        "d3rlpy": d3rlpy.__version__,
        "settings": settings,
    }
    if not (np.isfinite(result["fqe"]) and np.isfinite(result["critic"])):
        where = f" of {ckpt}" if ckpt is not None else ""
        raise O2OError(
            f"OPE{where} gave a non-finite value (fqe={fqe_v}, critic={result['critic']})"
        )
    if cache and out is not None:
        atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    return result


def _checkpoint_and_cache_file(
    algo_or_path: Any, ope_path: str | Path | None
) -> tuple[Path | None, Path | None]:
    """``(checkpoint path or None, cache file or None)``.

    A checkpoint's cache defaults to ``ope.json`` beside it.
    """
    ckpt: Path | None = None
    if isinstance(algo_or_path, str | Path):
        ckpt = Path(algo_or_path)
        if not ckpt.is_file():
            raise O2OError(f"checkpoint {ckpt} does not exist")
        if ope_path is None:
            ope_path = ckpt.parent / OPE_FILE
    return ckpt, (Path(ope_path) if ope_path is not None else None)


def _cached_result(out: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The cached OPE result in ``out`` if it was made with exactly ``settings``, else ``None``."""
    if not out.is_file():
        return None
    try:
        cached = json.loads(out.read_text())
    except json.JSONDecodeError:
        cached = None
    if isinstance(cached, dict) and cached.get("settings") == settings:
        return dict(cached)
    return None


def _fqe_value(algo: Any, ds: Any, s0: np.ndarray, n_steps: int, seed: int, hidden: list[int],
               batch_size: int, learning_rate: float, device: str,
               progress: bool) -> float:  # fmt: skip
    """Mean FQE ``Q(s0, pi(s0))`` after exactly ``n_steps`` FQE updates on ``ds``."""
    import d3rlpy
    from d3rlpy.models import VectorEncoderFactory
    from d3rlpy.ope import FQE, FQEConfig

    enc = VectorEncoderFactory(hidden)
    # FQE's target uses algo.predict_best_action on obs scaled by FQE's own scaler: pass the algo's
    cfg = FQEConfig(
        batch_size=batch_size,
        learning_rate=learning_rate,
        gamma=algo.config.gamma,
        encoder_factory=enc,
        observation_scaler=algo.config.observation_scaler,
        action_scaler=algo.config.action_scaler,
        reward_scaler=algo.config.reward_scaler,
    )
    d3rlpy.seed(int(seed))
    fqe = FQE(algo=algo, config=cfg, device=device)
    fit_exactly(fqe, ds, n_steps, "FQE", progress)
    return float(np.mean(fqe.predict_value(s0, algo.predict(s0))))


def estimate_candidate_ope(
    name: str, out_dir: str | Path, dataset: Any, n_steps: int, seed: int, **kwargs: Any
) -> dict[str, Any]:
    """:func:`estimate_ope` of ``out_dir/<name>/pretrained.d3`` (picklable, for Ray tasks)."""
    return estimate_ope(candidate_dir(out_dir, name) / PRETRAINED, dataset, n_steps, seed, **kwargs)


def load_ope(out_dir: str | Path, name: str, key: str = "fqe") -> float:
    """The cached estimate ``key`` (``"fqe"`` or ``"critic"``) of candidate ``name``.

    Raises
    ------
    O2OError
        If ``ope.json`` is missing or lacks ``key``.
    """
    p = candidate_dir(out_dir, name) / OPE_FILE
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise O2OError(f"{p}: no OPE result ({e}); run OPE first") from None
    if key not in data:
        raise O2OError(f"{p}: has no {key!r} estimate")
    return float(data[key])

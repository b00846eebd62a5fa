"""Offline pretraining of one candidate: idempotent, of picklable arguments.

:func:`pretrain` takes a spec, a dataset or its path, steps, an output folder
and a seed, so it can run in a Ray worker; a finished candidate is never
retrained.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.checks import check_positive_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.rl.pool.build import ActionBounds, build_algo, hparams
from o2o_select.rl.pool.checkpoints import atomic_save_algo
from o2o_select.rl.pool.layout import META, PRETRAINED, candidate_dir
from o2o_select.rl.pool.progress import progress_bar
from o2o_select.rl.pool.registry import quiet_d3rlpy
from o2o_select.rl.pool.spec import CandidateSpec, validate_spec


@dataclass
class PretrainResult:
    """Where a candidate's pretrained checkpoint lies and how it was made."""

    name: str
    path: str
    meta: dict[str, Any]
    skipped: bool


def load_dataset_arg(dataset: Any) -> Any:
    """A d3rlpy dataset from a dataset object or a path to a ``ReplayBuffer.dump`` file."""
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer, ReplayBufferBase

    if isinstance(dataset, ReplayBufferBase):
        return dataset
    if isinstance(dataset, str | os.PathLike):
        p = Path(dataset)
        if not p.is_file():
            raise O2OError(f"dataset file {p} does not exist")
        try:
            with p.open("rb") as f:
                return ReplayBuffer.load(f, InfiniteBuffer())
        except Exception as e:
            raise O2OError(f"{p}: not a d3rlpy dataset dump ({type(e).__name__}: {e})") from None
    raise O2OError(f"expected a d3rlpy dataset or a path, got {type(dataset).__name__}")


def dataset_fingerprint(dataset: Any) -> dict[str, Any]:
    """Cheap identity of a dataset: episode/transition counts and the reward sum."""
    eps = dataset.episodes
    return {
        "episodes": len(eps),
        "transitions": int(dataset.transition_count),
        "reward_sum": round(float(sum(float(np.sum(e.rewards)) for e in eps)), 6),
    }


def _bounds_json(action_bounds: ActionBounds | None) -> Any:
    if action_bounds is None:
        return None
    return [
        [float(x) for x in np.ravel(action_bounds[0])],
        [float(x) for x in np.ravel(action_bounds[1])],
    ]


def fit_exactly(learner: Any, dataset: Any, n_steps: int, label: str, progress: bool) -> None:
    """``learner.fit`` for exactly ``n_steps`` updates, without log files, with a progress bar.

    One epoch of ``n_steps``: d3rlpy runs ``n_steps // n_steps_per_epoch``
    epochs and drops any remainder.
    """
    from d3rlpy.logging import NoopAdapterFactory

    bar = progress_bar(n_steps, label, progress)
    learner.fit(
        dataset,
        n_steps=n_steps,
        n_steps_per_epoch=n_steps,
        logger_adapter=NoopAdapterFactory(),
        show_progress=False,
        callback=(lambda _a, _e, _s: bar.update(1)) if bar is not None else None,
    )
    if bar is not None:
        bar.close()


def pretrain(
    spec: CandidateSpec,
    dataset: Any,
    n_steps: int,
    out_dir: str | Path,
    seed: int,
    progress: bool = False,
    *,
    action_bounds: ActionBounds | None = None,
    device: str = "cpu:0",
) -> PretrainResult:
    """Pretrain one candidate offline for exactly ``n_steps`` gradient steps.

    Writes ``out_dir/<name>/pretrained.d3`` (atomically) and ``meta.json``.  If
    both exist for the same spec, steps, seed, bounds and dataset, nothing is
    trained (``skipped=True``).

    Parameters
    ----------
    dataset
        A d3rlpy dataset or the path of a ``ReplayBuffer.dump`` file.
    progress
        Show a tqdm bar on stderr.
    action_bounds
        The env's ``(low, high)``; adds a ``MinMaxActionScaler`` when not ±1.

    Raises
    ------
    O2OError
        If ``n_steps`` is not positive, the spec is invalid, or a finished
        checkpoint in that folder was made with different settings.
    """
    quiet_d3rlpy()
    import d3rlpy

    check_positive_int(n_steps, "pretraining steps")
    validate_spec(spec)
    ds = load_dataset_arg(dataset)
    cdir = candidate_dir(out_dir, spec.name)
    ckpt, meta_path = cdir / PRETRAINED, cdir / META
    want = {
        "spec": spec.to_dict(),
        "n_steps": n_steps,
        "seed": int(seed),
        "action_bounds": _bounds_json(action_bounds),
        "dataset": dataset_fingerprint(ds),
    }
    finished = _finished_meta(ckpt, meta_path, want)
    if finished is not None:
        return PretrainResult(spec.name, str(ckpt), finished, skipped=True)
    if action_bounds is None and "action_scaler" not in spec.overrides:
        _check_unit_actions(spec, ds)
    t0 = time.perf_counter()
    algo = build_algo(spec, ds, seed, device=device, action_bounds=action_bounds)
    d3rlpy.seed(int(seed))  # batch sampling draws from numpy's global RNG
    fit_exactly(algo, ds, n_steps, spec.name, progress)
    if algo.grad_step != n_steps:  # pragma: no cover - guards a d3rlpy behaviour change
        raise O2OError(f"candidate {spec.name!r}: fit ran {algo.grad_step} steps, asked {n_steps}")
    atomic_save_algo(algo, ckpt)
    meta = dict(want)
    meta.update(
        {
            "format": "o2o-pretrained/1",
            "grad_step": int(algo.grad_step),
            "wall_s": round(time.perf_counter() - t0, 3),
            "d3rlpy": d3rlpy.__version__,
            "hparams": hparams(spec),
        }
    )
    atomic_write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return PretrainResult(spec.name, str(ckpt), meta, skipped=False)


def _finished_meta(ckpt: Path, meta_path: Path, want: dict[str, Any]) -> dict[str, Any] | None:
    """The ``meta.json`` of a finished checkpoint made as ``want`` asks; ``None`` if unfinished.

    Raises
    ------
    O2OError
        If the finished checkpoint was made with other settings.
    """
    if not (ckpt.is_file() and meta_path.is_file()):
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError:
        return None
    if not isinstance(meta, dict):
        return None
    for k, v in want.items():
        if meta.get(k) != v:
            raise O2OError(
                f"{meta_path}: finished checkpoint has {k}={meta.get(k)!r}, asked {v!r}; "
                "remove the folder or use another output folder"
            )
    return meta


def _check_unit_actions(spec: CandidateSpec, ds: Any) -> None:
    """Refuse a dataset whose actions leave [-1, 1] when no scaler maps them there."""
    lo = min(float(np.min(e.actions)) for e in ds.episodes)
    hi = max(float(np.max(e.actions)) for e in ds.episodes)
    if lo < -1.0 - 1e-6 or hi > 1.0 + 1e-6:
        # d3rlpy policies act in [-1, 1]; without a scaler they could never match these actions
        raise O2OError(
            f"candidate {spec.name!r}: dataset actions span [{lo:g}, {hi:g}], beyond ±1; "
            "pass action_bounds (the env's) or an action_scaler override"
        )

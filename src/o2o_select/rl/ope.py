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
    load_dataset_arg,
    load_policy,
    quiet_d3rlpy,
)

OPE_FILE = "ope.json"

#: The estimates that can rank a pool (``ope_key``): FQE's, FQE's bounded score
#: (:func:`o2o_select.core.ope.bounded_score`), and the candidate's own critic.
RANKING_KEYS = ("fqe", "fqe-bounded", "critic")


def check_ranking_key(key: str, where: str = "ope_key") -> str:
    """``key`` if it names a ranking estimate (:data:`RANKING_KEYS`), else a one-line error."""
    if key not in RANKING_KEYS:
        raise O2OError(f"{where}: must be one of {', '.join(RANKING_KEYS)}, got {key!r}")
    return key


def _step_tag(steps: int) -> str:
    return f"{steps // 1000}k" if steps % 1000 == 0 else str(steps)


def named_estimates(result: dict[str, Any]) -> dict[str, float]:
    """Every estimate an :func:`estimate_ope` result holds, by name (a bank's ``estimates``).

    ``fqe``, ``fqe-bounded`` and ``critic``; for results with bounds, the raw and
    bounded FQE estimate at each recorded step count too (``fqe-3k``,
    ``fqe-bounded-3k``, ..., the final step count included).  Results cached by
    an older version (no bounds) give ``fqe`` and ``critic`` only.
    """
    from o2o_select.core.ope import bounded_score

    out = {"fqe": float(result["fqe"]), "critic": float(result["critic"])}
    bounds = result.get("bounds")
    if bounds is None:
        return out
    lo, hi = float(bounds[0]), float(bounds[1])
    out["fqe-bounded"] = bounded_score(out["fqe"], lo, hi)
    steps = {int(k): float(v) for k, v in dict(result.get("fqe_snapshots", {})).items()}
    steps[int(result["settings"]["n_steps"])] = out["fqe"]
    for k, v in sorted(steps.items()):
        out[f"fqe-{_step_tag(k)}"] = v
        out[f"fqe-bounded-{_step_tag(k)}"] = bounded_score(v, lo, hi)
    return out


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
    target_update_interval: int = 100,
    snapshots: Sequence[int] = (),
    ensemble: int = 1,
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
    snapshots
        Steps below ``n_steps`` at which the estimate is recorded too (one FQE run
        gives the estimate at every step count; free apart from the evaluation).
    ensemble
        FQE members: member 0 fits the dataset with ``seed``; member ``m >= 1`` fits
        a bootstrap resample of its episodes with seed ``seed + m``.  Their spread
        feeds the confidence report (:func:`o2o_select.core.ope.ranking_confidence`).
    target_update_interval
        d3rlpy FQE's hard target-copy interval.
    ope_path
        Cache file; defaults to ``ope.json`` beside a checkpoint path.  A
        cached result is reused when steps, seed, FQE settings, dataset and
        (for paths) the checkpoint's hash all match.

    Returns
    -------
    dict
        ``fqe`` (mean FQE ``Q(s0, pi(s0))`` over the episodes' first observations
        and the members), ``fqe_members``, ``fqe_snapshots`` (step -> estimate),
        ``s0_values`` (per member, per initial state), ``bounds`` (the attainable
        value range, :func:`o2o_select.core.ope.value_bounds`), ``fqe_bounded``
        (:func:`o2o_select.core.ope.bounded_score` of ``fqe``), ``critic`` (the
        candidate's own critic), plus the settings, ``n_initial_states`` and
        ``wall_s``.
    """
    quiet_d3rlpy()
    import d3rlpy

    from o2o_select.core.ope import bounded_score

    check_positive_int(n_steps, "FQE steps")
    check_positive_int(ensemble, "FQE ensemble")
    check_positive_int(target_update_interval, "FQE target_update_interval")
    snaps = sorted({int(k) for k in snapshots})
    if any(k < 1 or k >= n_steps for k in snaps):
        raise O2OError(f"FQE snapshots must lie in [1, {n_steps}), got {snaps}")
    ds = load_dataset_arg(dataset)
    ckpt, out = _checkpoint_and_cache_file(algo_or_path, ope_path)
    hidden = [int(h) for h in fqe_hidden]
    settings: dict[str, Any] = {
        "n_steps": n_steps,
        "seed": int(seed),
        "fqe_hidden": hidden,
        "batch_size": int(batch_size),
        "learning_rate": float(learning_rate),
        "target_update_interval": int(target_update_interval),
        "snapshots": snaps,
        "ensemble": int(ensemble),
        "dataset": dataset_fingerprint(ds),
        "checkpoint_sha256": file_sha256(ckpt) if ckpt is not None else None,
    }
    if cache and out is not None:
        cached = _cached_result(out, settings)
        if cached is not None:
            return cached

    t0 = time.perf_counter()
    algo = load_policy(ckpt, device, required=True) if ckpt is not None else algo_or_path
    if getattr(algo, "impl", None) is None:
        raise O2OError("estimate_ope needs a built (trained or loaded) algorithm")
    s0 = initial_observations(ds)
    fit = _FQEFit(hidden, int(batch_size), float(learning_rate), int(target_update_interval),
                  device, progress)  # fmt: skip
    members = [
        fit.run(algo, ds if m == 0 else _bootstrap(ds, seed, m), s0, n_steps, seed + m, snaps)
        for m in range(ensemble)
    ]
    values = np.stack([v for v, _ in members])  # (M, S)
    fqe_v = float(values.mean())
    bounds = dataset_value_bounds(ds, float(algo.config.gamma))
    result = {
        "fqe": fqe_v,
        "fqe_members": [float(v.mean()) for v, _ in members],
        "fqe_snapshots": {str(k): float(np.mean([snap[k] for _, snap in members])) for k in snaps},
        "s0_values": [[round(float(x), 6) for x in v] for v in values],
        "bounds": list(bounds),
        "fqe_bounded": bounded_score(fqe_v, *bounds),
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


def dataset_value_bounds(dataset: Any, gamma: float) -> tuple[float, float]:
    """:func:`o2o_select.core.ope.value_bounds` from the dataset's smallest and largest reward."""
    from o2o_select.core.ope import value_bounds

    rew = np.concatenate([np.asarray(e.rewards, dtype=float).ravel() for e in dataset.episodes])
    if rew.size == 0:
        raise O2OError("the dataset has no rewards; cannot bound its values")
    return value_bounds(float(rew.min()), float(rew.max()), gamma)


def _bootstrap(ds: Any, seed: int, member: int) -> Any:
    """``ds``'s episodes resampled with replacement (same count), seeded by ``(seed, member)``."""
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer

    eps = list(ds.episodes)
    rng = np.random.default_rng([int(seed), int(member)])
    idx = rng.integers(0, len(eps), len(eps))
    return ReplayBuffer(InfiniteBuffer(), episodes=[eps[i] for i in idx])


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


class _FQEFit:
    """d3rlpy FQE runs with fixed settings, recording the estimate at snapshot steps."""

    def __init__(self, hidden: list[int], batch_size: int, learning_rate: float,
                 target_update_interval: int, device: str, progress: bool) -> None:  # fmt: skip
        self.hidden, self.batch_size, self.learning_rate = hidden, batch_size, learning_rate
        self.target_update_interval, self.device, self.progress = (
            target_update_interval,
            device,
            progress,
        )

    def run(self, algo: Any, ds: Any, s0: np.ndarray, n_steps: int, seed: int,
            snapshots: list[int]) -> tuple[np.ndarray, dict[int, float]]:  # fmt: skip
        """``Q(s0, pi(s0))`` per initial state after exactly ``n_steps`` updates on ``ds``.

        Also returns the mean estimate after each of ``snapshots`` steps.
        """
        import d3rlpy
        from d3rlpy.logging import NoopAdapterFactory
        from d3rlpy.models import VectorEncoderFactory
        from d3rlpy.ope import FQE, FQEConfig

        from o2o_select.rl.pool import progress_bar

        enc = VectorEncoderFactory(self.hidden)
        # FQE's target uses algo.predict_best_action on obs scaled by FQE's own
        # scaler: pass the algo's.
        cfg = FQEConfig(
            batch_size=self.batch_size,
            learning_rate=self.learning_rate,
            gamma=algo.config.gamma,
            encoder_factory=enc,
            target_update_interval=self.target_update_interval,
            observation_scaler=algo.config.observation_scaler,
            action_scaler=algo.config.action_scaler,
            reward_scaler=algo.config.reward_scaler,
        )
        d3rlpy.seed(int(seed))
        fqe = FQE(algo=algo, config=cfg, device=self.device)
        a0 = algo.predict(s0)
        snap: dict[int, float] = {}
        wanted = set(snapshots)
        bar = progress_bar(n_steps, "FQE", self.progress)

        def on_step(_algo: Any, _epoch: int, step: int) -> None:
            if step in wanted:
                snap[step] = float(np.mean(fqe.predict_value(s0, a0)))
            if bar is not None:
                bar.update(1)

        # One epoch of n_steps: d3rlpy runs n_steps // n_steps_per_epoch epochs.
        fqe.fit(ds, n_steps=n_steps, n_steps_per_epoch=n_steps,
                logger_adapter=NoopAdapterFactory(), show_progress=False,
                callback=on_step)  # fmt: skip
        if bar is not None:
            bar.close()
        return np.asarray(fqe.predict_value(s0, a0), dtype=float).ravel(), snap


def estimate_candidate_ope(
    name: str, out_dir: str | Path, dataset: Any, n_steps: int, seed: int, **kwargs: Any
) -> dict[str, Any]:
    """:func:`estimate_ope` of ``out_dir/<name>/pretrained.d3`` (picklable, for Ray tasks)."""
    return estimate_ope(candidate_dir(out_dir, name) / PRETRAINED, dataset, n_steps, seed, **kwargs)


def confidence_report(
    names: Sequence[str], results: Sequence[dict[str, Any]], ope_key: str, seed: int = 0
) -> Any:
    """:func:`o2o_select.core.ope.ranking_confidence` of a pool's FQE results.

    ``results`` are :func:`estimate_ope` results in pool order.  Returns ``None``
    when the ranking is not FQE's (``ope_key == "critic"``) or a result was cached
    by a version that did not keep per-state values.
    """
    from o2o_select.core.ope import ranking_confidence

    if ope_key == "critic" or any("s0_values" not in r or "bounds" not in r for r in results):
        return None
    return ranking_confidence(
        names,
        [np.asarray(r["s0_values"], dtype=float) for r in results],
        (float(results[0]["bounds"][0]), float(results[0]["bounds"][1])),
        seed=seed,
        bounded=ope_key == "fqe-bounded",
    )


def confidence_lines(conf: dict[str, Any] | None) -> list[str]:
    """A confidence report (``OPEConfidence.to_dict()``) as markdown lines: table, warnings."""
    if conf is None:
        return ["No confidence report: the ranking is not FQE's, or its results are too old."]
    lo, hi = conf["bounds"]
    sources = " and ".join(conf["sources"])
    lines = [
        f"Attainable value range [{lo:.4g}, {hi:.4g}] (from the dataset's rewards and gamma). "
        f"The top pick `{conf['top']}` stays on top in {conf['p_top_stable']:.0%} of "
        f"{conf['resamples']} resamples of {sources}.",
        "",
        "| candidate | estimate | 95% interval | in range | P(top) |",
        "|---|---|---|---|---|",
    ]
    for c in sorted(conf["candidates"], key=lambda c: -c["score"]):
        lo_c, hi_c = c["interval"]
        lines.append(
            f"| {c['name']} | {c['estimate']:.4g} | [{lo_c:.4g}, {hi_c:.4g}] | "
            f"{'yes' if c['in_range'] else '**no**'} | {c['p_top']:.0%} |"
        )
    lines.append("")
    if conf["warnings"]:
        lines += [f"**Warning:** {w}." for w in conf["warnings"]]
    else:
        lines.append("No warning: every estimate is in range and the top pick is stable.")
    if len(conf["sources"]) == 1:
        lines.append(
            "The intervals resample initial states only: with one FQE run they do not "
            "measure FQE's own error (an ensemble does)."
        )
    return lines


def load_ope(out_dir: str | Path, name: str, key: str = "fqe") -> float:
    """The cached estimate ``key`` (a :func:`named_estimates` name) of candidate ``name``.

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
    named = named_estimates(data) if isinstance(data, dict) and "fqe" in data else {}
    if key not in named:
        raise O2OError(f"{p}: has no {key!r} estimate")
    return named[key]

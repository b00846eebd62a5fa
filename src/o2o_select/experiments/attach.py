"""Attach new off-policy estimates to a finished curve bank, without rebuilding it.

A bank's curves (every candidate fine-tuned and evaluated) do not depend on OPE; its
``ope`` field is only the ranking the strategies start from.  So a better estimator,
run on the bank's pretrained pool, can be attached afterwards: every estimate it
produces goes into the candidates' ``estimates`` (the ``o2o-curve-bank/1`` field), the
chosen one becomes ``ope``, what made them goes into ``estimates_meta``, and the
provenance records the OPE stage key, so the results page can say which OPE each bank
ranks by.  The estimates the bank carried before stay under their names (``fqe`` and
``critic`` of a v1 bank become ``fqe-v1`` and ``critic-v1`` as well).

The pool must be the one the bank was made from: when the bank records probe actions,
:func:`probe_mismatch` compares them with the pool's greedy actions.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank.jsonio import bank_from_dict, read_bank_json, write_bank
from o2o_select.core.errors import O2OError

#: Largest |action difference| on the probe states for a pool to count as the bank's.
PROBE_TOLERANCE = 1e-4


def probe_mismatch(bank_doc: dict[str, Any], pretrained: Sequence[Path]) -> float | None:
    """Largest |greedy action - recorded probe action| over candidates and probe states.

    ``pretrained`` are the pool's checkpoint files in the bank's candidate order.
    ``None`` when the bank records no probes.
    """
    from o2o_select.rl.probes import probe_actions

    states = bank_doc.get("probe_states")
    cands = bank_doc["candidates"]
    if states is None or any("probe_actions" not in c for c in cands):
        return None
    if len(pretrained) != len(cands):
        raise O2OError(f"{len(pretrained)} checkpoints for a bank of {len(cands)} candidates")
    worst = 0.0
    for path, c in zip(pretrained, cands, strict=True):
        got = np.asarray(probe_actions(path, states), dtype=float)
        want = np.asarray(c["probe_actions"], dtype=float)
        if got.shape != want.shape:
            raise O2OError(f"{path}: actions of shape {got.shape}, the bank has {want.shape}")
        worst = max(worst, float(np.max(np.abs(got - want))))
    return worst


def attach_estimates(
    bank_path: Path,
    results: Sequence[dict[str, Any]],
    ope_key: str,
    meta: dict[str, Any],
    out: Path,
    stage_keys: dict[str, str] | None = None,
    confidence: dict[str, Any] | None = None,
) -> Path:
    """Write ``bank_path`` with ``results``' estimates attached and ``ope_key`` as ``ope``.

    Parameters
    ----------
    bank_path
        The bank (``.json`` or ``.json.gz``).
    results
        :func:`o2o_select.rl.ope.estimate_ope` results, in the bank's candidate order.
    ope_key
        The estimate that becomes the candidates' ``ope``: any name
        :func:`o2o_select.rl.ope.named_estimates` gives.
    meta
        What made the estimates (estimator, settings, CPU seconds, how the pool was
        checked); recorded as ``provenance.ope_attached`` and, per name, in
        ``estimates_meta``.
    out
        Where to write the bank (may be ``bank_path``).
    stage_keys
        Keys to add to ``provenance.stage_keys`` (e.g. ``ope`` and ``sweep``).
    confidence
        The new ranking's confidence report (``OPEConfidence.to_dict()``), kept as
        ``provenance.ope_confidence``.

    Returns
    -------
    Path
        ``out``.
    """
    from o2o_select.rl.ope import named_estimates

    doc = read_bank_json(bank_path)
    cands = doc["candidates"]
    if len(results) != len(cands):
        raise O2OError(f"{bank_path}: {len(results)} OPE results for {len(cands)} candidates")
    named = [named_estimates(r) for r in results]
    if ope_key not in named[0]:
        raise O2OError(
            f"ope_key {ope_key!r}: not an estimate of these results ({sorted(named[0])})"
        )
    for c, est in zip(cands, named, strict=True):
        before = dict(c.get("estimates", {}))
        for old in ("fqe", "critic"):
            if (
                old in c
                and f"{old}-v1" not in before
                and "ope_attached" not in doc.get("provenance", {})
            ):
                before[f"{old}-v1"] = float(c[old])
        c["estimates"] = {**before, **est}
        c["ope"] = float(est[ope_key])
    prov = dict(doc.get("provenance", {}))
    prov["ope_attached"] = {**meta, "ope_key": ope_key}
    prov["ope_confidence"] = confidence
    if stage_keys:
        prov["stage_keys"] = {**dict(prov.get("stage_keys", {})), **stage_keys}
    doc["provenance"] = prov
    doc["estimates_meta"] = {
        **dict(doc.get("estimates_meta", {})),
        **{name: {k: v for k, v in meta.items() if k != "pool"} for name in named[0]},
    }
    bank = bank_from_dict(json.loads(json.dumps(doc)), bank_path)  # validates the result
    return write_bank(bank, out)


def _fqe_task(weights: str, dataset: str, n_steps: int, seed: int, hidden: list[int],
              snapshots: list[int], cache: str) -> dict[str, Any]:  # fmt: skip
    import torch

    from o2o_select.rl.ope import estimate_ope

    torch.set_num_threads(1)  # one task per core
    return dict(estimate_ope(weights, dataset, n_steps, seed, fqe_hidden=tuple(hidden),
                             snapshots=tuple(snapshots), ope_path=cache))  # fmt: skip


def attach_kept(
    bank_path: Path,
    kept_dir: Path,
    n_steps: int,
    ope_key: str,
    out: Path,
    *,
    fqe_hidden: Sequence[int] = (64, 64),
    snapshots: Sequence[int] = (),
    seed: int | None = None,
    cache_dir: Path | None = None,
    scale: Any = None,
    progress: bool | None = None,
) -> Path:
    """Run FQE on a bank's kept pool (:mod:`o2o_select.experiments.keep`) and attach it.

    Candidate ``k`` gets FQE seed ``seed + k`` (``seed`` defaults to the bank's pair
    seed, as the pipeline's OPE stage does), so cached results of the same settings in
    ``cache_dir`` (default ``KEPT/ope``) are reused.

    Raises
    ------
    O2OError
        The kept pool's candidates differ from the bank's, or its greedy actions differ
        from the bank's probe actions (not the pool the bank was made from), before any
        FQE runs.
    """
    from o2o_select.experiments.keep import load_kept
    from o2o_select.rl.ope import check_ranking_key, confidence_report
    from o2o_select.rl.scale import map_tasks

    check_ranking_key(ope_key, "--ope-key")
    doc = read_bank_json(bank_path)
    kept = load_kept(kept_dir)
    names = [str(c["name"]) for c in doc["candidates"]]
    if [c.name for c in kept.candidates] != names:
        raise O2OError(f"{kept.folder}: its candidates are not the bank's ({bank_path})")
    weights = [c.weights for c in kept.candidates]
    diff = probe_mismatch(doc, weights)
    if diff is None:
        raise O2OError(f"{bank_path}: records no probe actions; cannot check the kept pool")
    if diff > PROBE_TOLERANCE:
        raise O2OError(
            f"{kept.folder}: not the pool {bank_path.name} was made from (greedy actions "
            f"differ from its probe actions by up to {diff:.3g} > {PROBE_TOLERANCE})"
        )
    s0 = int(doc.get("seed", kept.seed)) if seed is None else int(seed)
    cache = cache_dir if cache_dir is not None else kept.folder / "ope"
    kws = [
        dict(
            weights=str(w),
            dataset=str(kept.dataset),
            n_steps=int(n_steps),
            seed=s0 + k,
            hidden=[int(h) for h in fqe_hidden],
            snapshots=[int(x) for x in snapshots],
            cache=str(cache / f"{n}.json"),
        )  # fmt: skip
        for k, (n, w) in enumerate(zip(names, weights, strict=True))
    ]
    results = map_tasks(_fqe_task, kws, scale, f"FQE {kept.label}", progress)
    conf = confidence_report(names, results, ope_key, seed=s0)
    meta = {
        "estimator": "fqe",
        "ope_steps": int(n_steps),
        "fqe_hidden": [int(h) for h in fqe_hidden],
        "snapshots": [int(x) for x in snapshots],
        "seed": s0,
        "pool": {"kept": kept.folder.name, "pool_key": kept.pool_key, "probe_max_abs_diff": diff},
        "cpu_s": float(sum(float(r.get("wall_s", 0.0)) for r in results)),
    }
    return attach_estimates(bank_path, results, ope_key, meta, out,
                            confidence=None if conf is None else conf.to_dict())  # fmt: skip


__all__ = ["PROBE_TOLERANCE", "attach_estimates", "attach_kept", "probe_mismatch"]

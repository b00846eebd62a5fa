"""Curve banks to and from JSON: dict conversion (unknown fields kept) and ``.json[.gz]`` files."""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank.model import FORMAT, BankCandidate, BankCheckpoint, CurveBank, Episodes
from o2o_select.core.bank.validate import raise_first, validate_bank
from o2o_select.core.checks import check_depth
from o2o_select.core.errors import BankError, O2OError
from o2o_select.core.fsutil import atomic_write_bytes, gunzip_capped, read_input_bytes
from o2o_select.core.jsonutil import load_json_text, numpy_default

# Fields this module understands; everything else is carried in ``extra``.
_BANK_KEYS = (
    "format",
    "env",
    "dataset",
    "seed",
    "finetune_steps",
    "eval_steps",
    "behavior_value",
    "random_value",
    "candidates",
)
_CANDIDATE_KEYS = ("name", "algo", "hparams", "ope", "checkpoints")
_EPISODE_KEYS = ("returns", "lengths")


def _episodes_from(block: dict[str, Any], keep_extra: bool) -> Episodes:
    extra = {k: v for k, v in block.items() if k not in _EPISODE_KEYS} if keep_extra else {}
    return Episodes(
        np.array(block["returns"], dtype=np.float64),
        np.array(block["lengths"], dtype=np.int64),
        extra,
    )


def _episodes_to(ep: Episodes) -> dict[str, Any]:
    return {"returns": ep.returns.tolist(), "lengths": ep.lengths.tolist()}


def _merge(known: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    # Known fields win; an unknown field never shadows one this module writes.
    out = dict(known)
    for k, v in extra.items():
        out.setdefault(k, v)
    return out


def bank_from_dict(obj: Any, path: str | os.PathLike[str] | None = None) -> CurveBank:
    """Build a :class:`CurveBank` from parsed JSON, validating it first.

    Unknown fields, at any level, are kept in the ``extra`` dictionaries.

    Raises
    ------
    BankError
        With the first problem found (see :func:`validate_bank`).
    """
    where = str(path) if path is not None else "<curve bank>"
    raise_first(validate_bank(obj, where))
    extra = {k: v for k, v in obj.items() if k not in _BANK_KEYS}
    seed = obj.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        # Not ours to reject (the format does not type it): keep it verbatim.
        extra["seed"], seed = seed, None
    cands = []
    for c in obj["candidates"]:
        c_extra = {k: v for k, v in c.items() if k not in _CANDIDATE_KEYS}
        hparams = c.get("hparams", {})
        if not isinstance(hparams, dict):
            c_extra["hparams"], hparams = hparams, {}
        checkpoints = []
        for p in c["checkpoints"]:
            train = p.get("train")
            checkpoints.append(
                BankCheckpoint(
                    eval=_episodes_from(p, keep_extra=False),
                    train=None if train is None else _episodes_from(train, keep_extra=True),
                    extra={k: v for k, v in p.items() if k not in (*_EPISODE_KEYS, "train")},
                )
            )
        algo = c.get("algo")
        cands.append(
            BankCandidate(
                name=c["name"],
                algo="" if algo is None else str(algo),
                hparams=dict(hparams),
                ope=float(c["ope"]),
                checkpoints=checkpoints,
                extra=c_extra,
            )
        )
    env, dataset = obj.get("env"), obj.get("dataset")
    return CurveBank(
        env="" if env is None else str(env),
        dataset="" if dataset is None else str(dataset),
        seed=seed,
        finetune_steps=obj["finetune_steps"],
        eval_steps=obj["eval_steps"],
        behavior_value=float(obj["behavior_value"]),
        random_value=float(obj["random_value"]),
        candidates=cands,
        extra=extra,
        path=None if path is None else str(path),
    )


def bank_to_dict(bank: CurveBank) -> dict[str, Any]:
    """The JSON object of ``bank`` (``extra`` fields included)."""
    cands = []
    for c in bank.candidates:
        ckpts = []
        for p in c.checkpoints:
            d = _episodes_to(p.eval)
            if p.train is not None:
                d["train"] = _merge(_episodes_to(p.train), p.train.extra)
            ckpts.append(_merge(d, p.extra))
        known: dict[str, Any] = {"name": c.name, "algo": c.algo}
        if c.hparams or "hparams" not in c.extra:
            known["hparams"] = dict(c.hparams)
        known.update(ope=float(c.ope), checkpoints=ckpts)
        cands.append(_merge(known, c.extra))
    top: dict[str, Any] = {"format": FORMAT, "env": bank.env, "dataset": bank.dataset}
    if bank.seed is not None:
        top["seed"] = int(bank.seed)
    top.update(
        finetune_steps=int(bank.finetune_steps),
        eval_steps=int(bank.eval_steps),
        behavior_value=float(bank.behavior_value),
        random_value=float(bank.random_value),
        candidates=cands,
    )
    return _merge(top, bank.extra)


def read_bank_json(path: str | os.PathLike[str]) -> Any:
    """Parse a bank file (``.json``, or gzip-compressed ``.json.gz``) without validating it.

    Raises
    ------
    BankError
        If the file is missing, unreadable, not gzip (``.gz``) or not JSON.
    """
    p = str(path)
    try:
        data = read_input_bytes(p, "bank")
        if p.endswith(".gz"):
            data = gunzip_capped(data, p)
        elif data[:2] == b"\x1f\x8b":
            raise BankError(f"{p}: cannot read: the file is gzip-compressed; name it *.json.gz")
        return check_depth(load_json_text(data, p), p)
    except BankError:
        raise
    except O2OError as e:
        raise BankError(str(e)) from None


def load_bank(path: str | os.PathLike[str]) -> CurveBank:
    """Read and validate a curve bank (``.json`` or ``.json.gz``).

    Raises
    ------
    BankError
        If the file cannot be read or breaks a rule of the format; the
        message names the file, candidate and checkpoint of the first problem.
    """
    return bank_from_dict(read_bank_json(path), str(path))


def write_bank(bank: CurveBank, path: str | os.PathLike[str]) -> Path:
    """Write ``bank`` as JSON (gzip-compressed if ``path`` ends with ``.gz``), atomically.

    The bank is validated first, so an invalid bank never reaches the disk.

    Raises
    ------
    BankError
        If the bank breaks a rule of the format or an extra field is not
        JSON-serialisable.
    """
    out = Path(path)
    obj = bank_to_dict(bank)
    raise_first(validate_bank(obj, str(out)))
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=numpy_default)
    except (TypeError, ValueError) as e:
        raise BankError(f"{out}: cannot write: {e}") from None
    data = text.encode("utf-8")
    if str(out).endswith(".gz"):
        data = gzip.compress(data, compresslevel=6, mtime=0)  # mtime=0: reproducible bytes
    atomic_write_bytes(out, data)
    return out

"""Policy files: atomic ``.d3`` saves with a recorded sha256, checked loads, and the safe format."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import (
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    check_sha256,
    record_sha256,
    sha256_file,
)


def atomic_save_algo(algo: Any, path: Path) -> None:
    """``algo.save`` to a temporary file, fsync, then rename: no half-written ``.d3``.

    The file's sha256 is recorded next to it (``<path>.sha256``, written
    before the rename), so :func:`load_d3` can refuse a file swapped in later.
    """
    with atomic_path(path) as tmp:
        algo.save(str(tmp))
        record_sha256(path, sha256_file(tmp))


SAFE_FORMAT = "o2o-policy/1"


def safe_paths(path: str | Path) -> tuple[Path, Path]:
    """The two files of the safe policy format: ``<stem>.pt`` and ``<stem>.json``.

    The first holds the weights, the second the config.
    """
    p = Path(path)
    return p.with_suffix(".pt"), p.with_suffix(".json")


def save_safe(algo: Any, path: str | Path, networks_only: bool = False) -> Path:
    """Write ``algo`` in the safe format.

    Weights as plain ``state_dict`` tensors in ``<stem>.pt`` (loadable with
    ``torch.load(weights_only=True)``) and its config as JSON in
    ``<stem>.json`` (with the weights' sha256).  No pickle of code objects is
    involved.

    Parameters
    ----------
    algo
        A built d3rlpy algorithm.
    path
        Where to write (``.pt`` and ``.json`` replace its suffix).
    networks_only
        Keep the networks (policy, critics, their targets) and drop the optimisers'
        state: a third of the size with Adam, enough for greedy actions, OPE and the
        critic's estimate; fine-tuning a policy loaded from it starts from fresh
        optimiser moments (recorded as ``"optimizers": false``).
    """
    import io

    import torch
    from d3rlpy import __version__ as d3_version
    from d3rlpy.base import LearnableConfigWithShape

    pt, js = safe_paths(path)
    buf = io.BytesIO()
    if networks_only:
        mods = algo.impl.modules.create_checkpointer("cpu:0").modules
        torch.save({k: v.state_dict() for k, v in mods.items() if isinstance(v, torch.nn.Module)},
                   buf)  # fmt: skip
    else:
        algo.impl.save_model(buf)
    data = buf.getvalue()
    config = LearnableConfigWithShape(
        observation_shape=algo.impl.observation_shape,
        action_size=algo.impl.action_size,
        config=algo.config,
    )
    import hashlib

    doc = {
        "format": SAFE_FORMAT,
        "d3rlpy": d3_version,
        "config": json.loads(config.serialize()),
        "weights": pt.name,
        "weights_sha256": hashlib.sha256(data).hexdigest(),
        "optimizers": not networks_only,
    }
    atomic_write_bytes(pt, data)
    atomic_write_text(js, json.dumps(doc, indent=1) + "\n")
    return pt


def load_safe(path: str | Path, device: str = "cpu:0") -> Any:
    """Load a policy written by :func:`save_safe` without unpickling anything but tensors.

    Raises
    ------
    O2OError
        Missing or malformed files, a weights sha256 that differs from the
        config's record, or weights that are not plain tensors (one line).
    """
    import hashlib
    import io

    import torch
    from d3rlpy.base import LearnableConfigWithShape

    pt, js = safe_paths(path)
    try:
        doc = json.loads(js.read_text())
        data = pt.read_bytes()
    except (OSError, ValueError, RecursionError) as e:
        raise O2OError(f"{js}: not a readable o2o policy ({type(e).__name__})") from None
    if (
        not isinstance(doc, dict)
        or doc.get("format") != SAFE_FORMAT
        or not isinstance(doc.get("config"), dict)
    ):
        raise O2OError(f"{js}: not an {SAFE_FORMAT} policy description")
    if hashlib.sha256(data).hexdigest() != doc.get("weights_sha256"):
        raise O2OError(
            f"{pt}: sha256 differs from the one recorded in {js.name}; refusing to load it"
        )
    try:
        states = torch.load(
            io.BytesIO(data), map_location="cpu", weights_only=True
        )  # tensors only, or refuse
        config = LearnableConfigWithShape.deserialize(json.dumps(doc["config"]))
        algo = config.create(device)
        if doc.get("optimizers", True):
            algo.impl.load_model(io.BytesIO(data))
        else:  # networks only (save_safe(networks_only=True)): optimisers stay fresh
            mods = algo.impl.modules.create_checkpointer(device).modules
            nets = {k: v for k, v in mods.items() if isinstance(v, torch.nn.Module)}
            if set(nets) != set(states):
                raise ValueError(f"networks {sorted(states)} != {sorted(nets)}")
            for k, v in nets.items():
                v.load_state_dict(states[k])
    except Exception as e:  # noqa: BLE001 - torch/d3rlpy raise assorted errors on foreign files
        raise O2OError(
            f"{pt}: not a loadable o2o policy ({type(e).__name__}: {str(e)[:80]})"
        ) from None
    return algo


def load_policy(path: str | Path, device: str = "cpu:0", required: bool = True) -> Any:
    """Load a policy file of either format: the safe ``.pt`` + ``.json`` or a ``.d3``.

    ``required`` is :func:`load_d3`'s (a ``.d3`` needs its recorded sha256).
    """
    p = Path(path)
    if p.suffix in (".pt", ".json"):
        return load_safe(p, device)
    return load_d3(p, device, required)


def load_d3(path: str | Path, device: str = "cpu:0", required: bool = True) -> Any:
    """``d3rlpy.load_learnable`` after checking the file against its recorded sha256.

    A ``.d3`` is a pickle: loading one runs whatever code it holds, so only
    files this program wrote (sha256 recorded) are loaded when ``required``.

    Raises
    ------
    O2OError
        Missing file, a missing (when ``required``) or mismatching sha256, or a
        file d3rlpy cannot read (truncated, foreign), in one line.
    """
    import d3rlpy

    p = Path(path)
    if not p.is_file():
        raise O2OError(f"{p}: no such checkpoint")
    check_sha256(p, required)
    try:
        return d3rlpy.load_learnable(str(p), device=device)
    except Exception as e:  # noqa: BLE001 - pickle/torch raise assorted errors on damaged files
        raise O2OError(
            f"{p}: not a d3rlpy policy, or a damaged one ({type(e).__name__}: {str(e)[:80]})"
        ) from None

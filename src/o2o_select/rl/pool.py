"""The candidate pool: specs, pool files, building and offline pretraining.

A :class:`CandidateSpec` names a d3rlpy algorithm and overrides of its config
fields; it is plain JSON so it can travel in result files and to Ray workers.
:func:`pretrain` is a top-level function of picklable arguments (spec, dataset
or its path, steps, output folder, seed) and is idempotent: a finished
candidate is never retrained.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import (
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    check_sha256,
    record_sha256,
    sha256_file,
)

#: Override keys that are not config fields: shorthands expanded by us.
SHORTHANDS = ("hidden_units",)

#: The paper's four algorithm families.
PAPER_ALGOS = ("AWAC", "IQL", "CalQL", "ReBRAC")

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]*$")

PRETRAINED = "pretrained.d3"
META = "meta.json"

ActionBounds = tuple[Sequence[float], Sequence[float]]


# -- logging -------------------------------------------------------------------
def quiet_d3rlpy() -> None:
    """Import d3rlpy and silence its structlog output below ERROR.

    d3rlpy configures structlog at import; re-configuring afterwards wins.
    """
    import d3rlpy  # noqa: F401
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))


# -- specs -----------------------------------------------------------------------
@dataclass
class CandidateSpec:
    """One candidate: a d3rlpy algorithm name plus config overrides.

    ``algo`` is the d3rlpy class name (``"IQL"``, ``"CalQL"``...); ``overrides``
    maps config field names (or the ``hidden_units`` shorthand) to JSON values.
    Factory and scaler fields take d3rlpy's serialized form
    ``{"type": "vector", "params": {...}}`` or just the type name.
    """

    name: str
    algo: str
    overrides: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"name": self.name, "algo": self.algo, "overrides": copy.deepcopy(self.overrides)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CandidateSpec:
        """Inverse of :meth:`to_dict` (validated)."""
        spec = cls(str(d["name"]), resolve_algo(str(d["algo"]))[0], dict(d.get("overrides", {})))
        validate_spec(spec)
        return spec


@lru_cache(maxsize=1)
def _algo_registry() -> dict[str, tuple[str, Any]]:
    """Lower-cased, punctuation-free name -> (class name, Config class) of usable algos."""
    quiet_d3rlpy()
    import d3rlpy.algos as algos
    from d3rlpy.algos.qlearning.base import QLearningAlgoBase
    from d3rlpy.constants import ActionSpace

    reg: dict[str, tuple[str, Any]] = {}
    for attr in dir(algos):
        if not attr.endswith("Config") or attr == "Config":
            continue
        cfg_cls = getattr(algos, attr)
        try:
            algo = cfg_cls().create(device="cpu:0")
        except Exception:  # base classes and algos needing arguments are not candidates
            continue
        # the pipeline needs fit_online, predict_value and continuous actions
        if not isinstance(algo, QLearningAlgoBase):
            continue
        if algo.get_action_type() != ActionSpace.CONTINUOUS:
            continue
        name = attr[: -len("Config")]
        reg[_norm(name)] = (name, cfg_cls)
    return reg


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower().replace("+", "plus"))


def resolve_algo(name: str) -> tuple[str, Any]:
    """``(class name, Config class)`` of a d3rlpy algorithm, case-insensitively.

    Raises
    ------
    O2OError
        If no continuous-action Q-learning algorithm of d3rlpy has that name.
    """
    key = _norm(name.removesuffix("Config").removesuffix("config"))
    reg = _algo_registry()
    if key not in reg:
        known = ", ".join(sorted(v[0] for v in reg.values()))
        raise O2OError(f"unknown algorithm {name!r}; known: {known}")
    return reg[key]


def config_fields(algo: str) -> dict[str, Any]:
    """Config field name -> d3rlpy default value for ``algo``."""
    cfg = resolve_algo(algo)[1]()
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def learning_rate_fields(algo: str) -> list[str]:
    """The config fields of ``algo`` whose names end in ``learning_rate``."""
    return [k for k in config_fields(algo) if k.endswith("learning_rate")]


def _fmt_num(x: float) -> str:
    return np.format_float_scientific(float(x), trim="-", exp_digits=1)


def default_grid(
    algos: Sequence[str] = PAPER_ALGOS, overrides: Mapping[str, Any] | None = None
) -> list[CandidateSpec]:
    """The paper's pool: each algorithm x {default, half} batch x {default, half} rates.

    "half" learning rate halves *every* ``*learning_rate`` field; everything else
    keeps d3rlpy's defaults (plus ``overrides``, e.g. small networks for tests).
    """
    specs = []
    for a in algos:
        name, _ = resolve_algo(a)
        for lr_half in (False, True):
            for bs_half in (False, True):
                specs.append(_grid_spec(name, "half" if bs_half else "default",
                                        "half" if lr_half else "default", overrides or {}))
    return specs


def _grid_spec(algo: str, bs: Any, lr: Any, overrides: Mapping[str, Any]) -> CandidateSpec:
    """One grid point; ``bs``/``lr`` are "default", "half" or a number."""
    defaults = config_fields(algo)
    ov: dict[str, Any] = copy.deepcopy(dict(overrides))
    if bs == "default":
        bs_val = int(ov.get("batch_size", defaults["batch_size"]))
    elif bs == "half":
        bs_val = max(1, int(ov.get("batch_size", defaults["batch_size"])) // 2)
        ov["batch_size"] = bs_val
    elif isinstance(bs, int) and not isinstance(bs, bool) and bs > 0:
        bs_val = ov["batch_size"] = bs
    else:
        raise O2OError(f"grid batch_size entry {bs!r} must be 'default', 'half' or a positive integer")
    lr_fields = [k for k in defaults if k.endswith("learning_rate")]
    if lr == "default":
        lr_tag = _fmt_num(ov.get(lr_fields[0], defaults[lr_fields[0]])) if lr_fields else "default"
    elif lr == "half":
        for k in lr_fields:
            ov[k] = float(ov.get(k, defaults[k])) / 2
        lr_tag = "half"
    elif isinstance(lr, int | float) and not isinstance(lr, bool) and lr > 0:
        for k in lr_fields:
            ov[k] = float(lr)
        lr_tag = _fmt_num(lr)
    else:
        raise O2OError(f"grid learning_rate entry {lr!r} must be 'default', 'half' or a positive number")
    return CandidateSpec(f"{algo}-bs{bs_val}-lr{lr_tag}", algo, ov)


# -- config building ---------------------------------------------------------------
def _factory_value(value: Any) -> Any:
    """Normalise a factory/scaler override to d3rlpy's serialized dict."""
    if isinstance(value, str):
        return {"type": value, "params": {}}
    if isinstance(value, Mapping) and "type" in value:
        extra = set(value) - {"type", "params"}
        if extra:
            raise ValueError(f"unexpected keys {sorted(extra)} (expected 'type' and 'params')")
        return {"type": value["type"], "params": dict(value.get("params", {}))}
    raise ValueError(f"expected a type name or {{'type': ..., 'params': {{...}}}}, got {value!r}")


def _check_scalar(default: Any, value: Any) -> None:
    """Type-check a plain field (d3rlpy's decoder would silently coerce)."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif isinstance(default, str):
        ok = isinstance(value, str)
    else:
        ok = True
    if not ok:
        raise ValueError(f"expected {type(default).__name__}, got {value!r}")


#: Largest hidden layer a candidate network may ask for.
MAX_HIDDEN = 16_384
#: Largest value of any integer setting (batch size, counts, intervals).
MAX_INT_SETTING = 10**9


def _check_range(name: str, value: Any) -> None:
    """Refuse settings no training run can use (d3rlpy accepts them and fails later, or never)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"must be a finite number, got {value!r}")
    if isinstance(value, int) and not 0 <= value <= MAX_INT_SETTING:
        raise ValueError(f"must be an integer in [0, {MAX_INT_SETTING}], got {value!r}")
    if name == "batch_size" and value < 1:
        raise ValueError(f"must be a positive integer, got {value!r}")
    if name.endswith("learning_rate") and not 0 < value <= 1:
        raise ValueError(f"must be in (0, 1], got {value!r}")
    if name in ("gamma", "tau", "expectile") and not 0 <= value <= 1:
        raise ValueError(f"must be in [0, 1], got {value!r}")


def _expand(algo: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Overrides as d3rlpy serialized-config entries (shorthands expanded)."""
    cfg_cls = resolve_algo(algo)[1]
    ser = cfg_cls().serialize_to_dict()
    out: dict[str, Any] = {}
    hidden = overrides.get("hidden_units")
    if hidden is not None:
        if not (isinstance(hidden, Sequence) and not isinstance(hidden, str) and hidden
                and len(hidden) <= 64
                and all(isinstance(h, int) and not isinstance(h, bool) and 0 < h <= MAX_HIDDEN for h in hidden)):
            raise _FieldError("hidden_units", f"expected a list of at most 64 integers in [1, {MAX_HIDDEN}], "
                                              f"got {str(hidden)[:60]}")
        for k in ser:
            if k.endswith("encoder_factory"):
                out[k] = {"type": "vector", "params": {"hidden_units": list(hidden)}}
    for k, v in overrides.items():
        if k in SHORTHANDS:
            continue
        if k not in ser:
            raise _FieldError(k, "unknown config field")
        try:
            if isinstance(ser[k], dict) and "type" in ser[k]:
                out[k] = _factory_value(v)
            else:
                _check_scalar(getattr(cfg_cls(), k), v)
                _check_range(k, v)
                out[k] = v
        except ValueError as e:
            raise _FieldError(k, str(e)) from None
    return out


class _FieldError(Exception):
    """An override problem, tagged with its field (callers add file and candidate)."""

    def __init__(self, field_name: str, msg: str) -> None:
        super().__init__(msg)
        self.field_name = field_name
        self.msg = msg


def _make_config(algo: str, overrides: Mapping[str, Any]) -> Any:
    """Build the d3rlpy config; raises :class:`_FieldError` naming the bad field."""
    cfg_cls = resolve_algo(algo)[1]
    entries = _expand(algo, overrides)
    base = cfg_cls().serialize_to_dict()
    for k, v in entries.items():
        if isinstance(v, dict) and "type" in v:
            # unknown factory params are silently dropped by d3rlpy's decoder: check them
            probe = dict(base)
            probe[k] = {"type": v["type"], "params": {}}
            try:
                obj = getattr(cfg_cls.deserialize_from_dict(probe), k)
            except KeyError:
                raise _FieldError(k, f"unknown type {v['type']!r}") from None
            except Exception as e:
                raise _FieldError(k, str(e)) from None
            known = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else set()
            bad = set(v["params"]) - known
            if bad:
                raise _FieldError(k, f"unknown parameter(s) {sorted(bad)} of type {v['type']!r}")
    merged = dict(base)
    merged.update(entries)
    try:
        decoded = cfg_cls.deserialize_from_dict(merged)
    except Exception:
        pass
    else:
        # take only the overridden fields: a full round trip perturbs defaults (0 -> 0.0)
        return dataclasses.replace(cfg_cls(), **{k: getattr(decoded, k) for k in entries})
    for k, v in entries.items():  # find the culprit for the message
        probe = dict(base)
        probe[k] = v
        try:
            cfg_cls.deserialize_from_dict(probe)
        except Exception as e:
            raise _FieldError(k, f"{type(e).__name__}: {e}") from None
    raise _FieldError("?", "the overrides do not form a valid config together")


def validate_spec(spec: CandidateSpec, where: str = "") -> None:
    """Raise :class:`O2OError` if the spec's name, algorithm or overrides are unusable."""
    at = f"{where}: " if where else ""
    if not isinstance(spec.name, str) or len(spec.name) > 100 or not _NAME_RE.fullmatch(spec.name):
        raise O2OError(f"{at}candidate name {spec.name!r} must match {_NAME_RE.pattern} "
                       "(it names a folder)")
    try:
        name, _ = resolve_algo(spec.algo)
    except O2OError as e:
        raise O2OError(f"{at}candidate {spec.name!r}: {e}") from None
    try:
        json.dumps(spec.overrides)
    except (TypeError, ValueError) as e:
        raise O2OError(f"{at}candidate {spec.name!r}: overrides are not JSON-serialisable ({e})") from None
    try:
        _make_config(name, spec.overrides)
    except _FieldError as e:
        raise O2OError(f"{at}candidate {spec.name!r}: field {e.field_name!r}: {e.msg}") from None


def spec_config(spec: CandidateSpec, action_bounds: ActionBounds | None = None) -> Any:
    """The d3rlpy config of ``spec``.

    With ``action_bounds`` not all ±1 (and no ``action_scaler`` override) a
    ``MinMaxActionScaler`` with those bounds is added: d3rlpy policies act in
    [-1, 1].
    """
    from d3rlpy.preprocessing import MinMaxActionScaler

    validate_spec(spec)
    cfg = _make_config(resolve_algo(spec.algo)[0], spec.overrides)
    if action_bounds is not None and "action_scaler" not in spec.overrides:
        low = np.asarray(action_bounds[0], dtype=np.float64).ravel()
        high = np.asarray(action_bounds[1], dtype=np.float64).ravel()
        if low.shape != high.shape or not np.all(np.isfinite(low)) or not np.all(np.isfinite(high)):
            raise O2OError(f"action bounds must be finite and of equal shape, got {low} / {high}")
        if not (np.allclose(low, -1.0) and np.allclose(high, 1.0)):
            cfg = dataclasses.replace(cfg, action_scaler=MinMaxActionScaler(minimum=low, maximum=high))
    return cfg


def hparams(spec: CandidateSpec) -> dict[str, Any]:
    """Resolved batch size and learning rates of ``spec`` (for reports and banks)."""
    cfg = spec_config(spec)
    out: dict[str, Any] = {"batch_size": cfg.batch_size}
    lrs = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name.endswith("learning_rate")}
    if "actor_learning_rate" in lrs:
        out["learning_rate"] = lrs["actor_learning_rate"]
    out.update(lrs)
    if "hidden_units" in spec.overrides:
        out["hidden_units"] = list(spec.overrides["hidden_units"])
    return out


def env_action_bounds(env: Any) -> tuple[list[float], list[float]]:
    """``(low, high)`` of a gymnasium env's Box action space."""
    return env.action_space.low.astype(float).tolist(), env.action_space.high.astype(float).tolist()


def build_algo(
    spec: CandidateSpec,
    env_or_shapes: Any,
    seed: int,
    device: str = "cpu:0",
    action_bounds: ActionBounds | None = None,
) -> Any:
    """A d3rlpy algorithm for ``spec`` with its networks built.

    Parameters
    ----------
    env_or_shapes
        A gymnasium env (shapes and action bounds taken from it), a d3rlpy
        dataset (``ReplayBuffer``; scalers are fitted on it), or
        ``(observation_shape, action_size)``.
    seed
        Seeds d3rlpy (``random``, numpy, torch) before the weights are drawn.
    action_bounds
        ``(low, high)`` when not given by an env; see :func:`spec_config`.
    """
    quiet_d3rlpy()
    import d3rlpy
    from d3rlpy.algos.utility import build_scalers_with_env, build_scalers_with_transition_picker
    from d3rlpy.dataset import ReplayBufferBase

    is_env = hasattr(env_or_shapes, "action_space") and hasattr(env_or_shapes, "step")
    if is_env and action_bounds is None:
        action_bounds = env_action_bounds(env_or_shapes)
    cfg = spec_config(spec, action_bounds)
    d3rlpy.seed(int(seed))
    algo = cfg.create(device=device)
    if is_env:
        build_scalers_with_env(algo, env_or_shapes)
        algo.build_with_env(env_or_shapes)
    elif isinstance(env_or_shapes, ReplayBufferBase):
        build_scalers_with_transition_picker(algo, env_or_shapes)
        algo.build_with_dataset(env_or_shapes)
    else:
        try:
            obs_shape, action_size = env_or_shapes
            obs_shape = tuple(int(s) for s in obs_shape)
            action_size = int(action_size)
        except (TypeError, ValueError):
            raise O2OError("build_algo needs an env, a d3rlpy dataset or "
                           f"(observation_shape, action_size), got {env_or_shapes!r}") from None
        for s in (algo.observation_scaler, algo.action_scaler, algo.reward_scaler):
            if s is not None and not s.built:
                raise O2OError(f"candidate {spec.name!r}: {type(s).__name__} needs data to fit; "
                               "pass the dataset instead of shapes")
        algo.create_impl(obs_shape, action_size)
    return algo


# -- pool files ---------------------------------------------------------------------
def load_pool_file(path: str | Path) -> list[CandidateSpec]:
    """Read candidate specs from a ``.json`` or ``.toml`` pool file.

    Accepted shapes: a list of entries (JSON), or a table with ``candidates``
    (a list) and/or ``grid`` (a table or a list of tables).  An entry is
    ``{"algo": ..., "name": ..., "overrides": {...}}``; other keys of an entry
    are overrides too.  A grid is ``{"algos": [...], "batch_size": [...],
    "learning_rate": [...], "overrides": {...}}`` with entries ``"default"``,
    ``"half"`` or numbers.

    Raises
    ------
    O2OError
        Naming the file, candidate and field of any problem.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise O2OError(f"{p}: cannot read pool file ({e.strerror})") from None
    try:
        if p.suffix.lower() == ".json":
            data: Any = json.loads(raw)
        elif p.suffix.lower() == ".toml":
            data = tomllib.loads(raw.decode("utf-8"))
        else:
            raise O2OError(f"{p}: pool files must end in .json or .toml")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise O2OError(f"{p}: not valid {p.suffix[1:].upper()}: {e}") from None
    entries: list[Any]
    if isinstance(data, list):
        entries = data
    elif isinstance(data, dict):
        unknown = set(data) - {"candidates", "grid"}
        if unknown:
            raise O2OError(f"{p}: unknown top-level key(s) {sorted(unknown)}; expected 'candidates' and/or 'grid'")
        cands = data.get("candidates", [])
        if not isinstance(cands, list):
            raise O2OError(f"{p}: 'candidates' must be a list")
        grids = data.get("grid", [])
        grids = [grids] if isinstance(grids, dict) else grids
        if not isinstance(grids, list):
            raise O2OError(f"{p}: 'grid' must be a table or a list of tables")
        entries = list(cands) + [{"grid": g} for g in grids]
    else:
        raise O2OError(f"{p}: a pool file holds a list of candidates or a table")
    specs: list[CandidateSpec] = []
    for k, entry in enumerate(entries):
        specs.extend(_entry_specs(p, k, entry))
    if not specs:
        raise O2OError(f"{p}: no candidates")
    seen: set[str] = set()
    for s in specs:
        if s.name in seen:
            raise O2OError(f"{p}: candidate name {s.name!r} appears twice")
        seen.add(s.name)
        validate_spec(s, str(p))
    return specs


def _entry_specs(p: Path, k: int, e: Any) -> list[CandidateSpec]:
    if not isinstance(e, dict):
        raise O2OError(f"{p}: entry {k} must be a table/object, got {e!r}")
    if "grid" in e:
        if set(e) != {"grid"}:
            raise O2OError(f"{p}: entry {k}: a grid entry holds only 'grid'")
        return _grid_specs(p, k, e["grid"])
    if "algo" not in e:
        raise O2OError(f"{p}: entry {k} has no 'algo'")
    label = e.get("name", f"entry {k}")
    try:
        algo, _ = resolve_algo(str(e["algo"]))
    except O2OError as err:
        raise O2OError(f"{p}: candidate {label!r}: {err}") from None
    overrides = e.get("overrides", {})
    if not isinstance(overrides, dict):
        raise O2OError(f"{p}: candidate {label!r}: 'overrides' must be a table/object")
    overrides = dict(overrides)
    for key, v in e.items():
        if key not in ("name", "algo", "overrides"):
            overrides[key] = v
    name = e.get("name") or _auto_name(algo, overrides, k)
    return [CandidateSpec(str(name), algo, overrides)]


def _auto_name(algo: str, overrides: Mapping[str, Any], k: int) -> str:
    parts = [algo]
    if "batch_size" in overrides:
        parts.append(f"bs{overrides['batch_size']}")
    return "-".join(parts + [str(k)])


def _grid_specs(p: Path, k: int, g: Any) -> list[CandidateSpec]:
    if not isinstance(g, dict):
        raise O2OError(f"{p}: grid {k} must be a table/object")
    unknown = set(g) - {"algos", "batch_size", "learning_rate", "overrides"}
    if unknown:
        raise O2OError(f"{p}: grid {k}: unknown key(s) {sorted(unknown)}")
    algos = g.get("algos", list(PAPER_ALGOS))
    bss = g.get("batch_size", ["default", "half"])
    lrs = g.get("learning_rate", ["default", "half"])
    ov = g.get("overrides", {})
    for key, val in (("algos", algos), ("batch_size", bss), ("learning_rate", lrs)):
        if not isinstance(val, list) or not val:
            raise O2OError(f"{p}: grid {k}: '{key}' must be a non-empty list")
    if not isinstance(ov, dict):
        raise O2OError(f"{p}: grid {k}: 'overrides' must be a table/object")
    out = []
    for a in algos:
        try:
            name, _ = resolve_algo(str(a))
        except O2OError as err:
            raise O2OError(f"{p}: grid {k}: {err}") from None
        for lr in lrs:
            for bs in bss:
                try:
                    out.append(_grid_spec(name, bs, lr, ov))
                except O2OError as err:
                    raise O2OError(f"{p}: grid {k}: {err}") from None
    return out


def save_pool_file(specs: Iterable[CandidateSpec], path: str | Path) -> None:
    """Write specs as a JSON pool file (``load_pool_file`` reads it back)."""
    atomic_write_text(Path(path), json.dumps([s.to_dict() for s in specs], indent=2) + "\n")


# -- pretraining --------------------------------------------------------------------------
@dataclass
class PretrainResult:
    """Where a candidate's pretrained checkpoint lies and how it was made."""

    name: str
    path: str
    meta: dict[str, Any]
    skipped: bool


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
    """The two files of the safe policy format: ``<stem>.pt`` (weights) and ``<stem>.json`` (config)."""
    p = Path(path)
    return p.with_suffix(".pt"), p.with_suffix(".json")


def save_safe(algo: Any, path: str | Path) -> Path:
    """Write ``algo`` in the safe format: weights as plain ``state_dict`` tensors in
    ``<stem>.pt`` (loadable with ``torch.load(weights_only=True)``) and its config as JSON
    in ``<stem>.json`` (with the weights' sha256).  No pickle of code objects is involved.
    """
    import io

    from d3rlpy import __version__ as d3_version
    from d3rlpy.base import LearnableConfigWithShape

    pt, js = safe_paths(path)
    buf = io.BytesIO()
    algo.impl.save_model(buf)
    data = buf.getvalue()
    config = LearnableConfigWithShape(observation_shape=algo.impl.observation_shape,
                                      action_size=algo.impl.action_size, config=algo.config)
    import hashlib

    doc = {"format": SAFE_FORMAT, "d3rlpy": d3_version, "config": json.loads(config.serialize()),
           "weights": pt.name, "weights_sha256": hashlib.sha256(data).hexdigest()}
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
    if not isinstance(doc, dict) or doc.get("format") != SAFE_FORMAT or not isinstance(doc.get("config"), dict):
        raise O2OError(f"{js}: not an {SAFE_FORMAT} policy description")
    if hashlib.sha256(data).hexdigest() != doc.get("weights_sha256"):
        raise O2OError(f"{pt}: sha256 differs from the one recorded in {js.name}; refusing to load it")
    try:
        torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)  # tensors only, or refuse
        config = LearnableConfigWithShape.deserialize(json.dumps(doc["config"]))
        algo = config.create(device)
        algo.impl.load_model(io.BytesIO(data))
    except Exception as e:  # noqa: BLE001 - torch/d3rlpy raise assorted errors on foreign files
        raise O2OError(f"{pt}: not a loadable o2o policy ({type(e).__name__}: {str(e)[:80]})") from None
    return algo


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
        raise O2OError(f"{p}: not a d3rlpy policy, or a damaged one ({type(e).__name__}: {str(e)[:80]})") from None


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


def candidate_dir(out_dir: str | Path, name: str) -> Path:
    """``out_dir/<name>``."""
    return Path(out_dir) / name


def _bounds_json(action_bounds: ActionBounds | None) -> Any:
    if action_bounds is None:
        return None
    return [[float(x) for x in np.ravel(action_bounds[0])], [float(x) for x in np.ravel(action_bounds[1])]]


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

    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps <= 0:
        raise O2OError(f"pretraining steps must be a positive integer, got {n_steps!r}")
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
    if ckpt.is_file() and meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError:
            meta = None
        if isinstance(meta, dict):
            for k, v in want.items():
                if meta.get(k) != v:
                    raise O2OError(
                        f"{meta_path}: finished checkpoint has {k}={meta.get(k)!r}, asked {v!r}; "
                        "remove the folder or use another output folder"
                    )
            return PretrainResult(spec.name, str(ckpt), meta, skipped=True)

    if action_bounds is None and "action_scaler" not in spec.overrides:
        lo = min(float(np.min(e.actions)) for e in ds.episodes)
        hi = max(float(np.max(e.actions)) for e in ds.episodes)
        if lo < -1.0 - 1e-6 or hi > 1.0 + 1e-6:
            # d3rlpy policies act in [-1, 1]; without a scaler they could never match these actions
            raise O2OError(
                f"candidate {spec.name!r}: dataset actions span [{lo:g}, {hi:g}], beyond ±1; "
                "pass action_bounds (the env's) or an action_scaler override"
            )
    t0 = time.perf_counter()
    algo = build_algo(spec, ds, seed, device=device, action_bounds=action_bounds)
    d3rlpy.seed(int(seed))  # batch sampling draws from numpy's global RNG
    fit_exactly(algo, ds, n_steps, spec.name, progress)
    if algo.grad_step != n_steps:  # pragma: no cover - guards a d3rlpy behaviour change
        raise O2OError(f"candidate {spec.name!r}: fit ran {algo.grad_step} steps, asked {n_steps}")
    atomic_save_algo(algo, ckpt)
    meta = dict(want)
    meta.update({
        "format": "o2o-pretrained/1",
        "grad_step": int(algo.grad_step),
        "wall_s": round(time.perf_counter() - t0, 3),
        "d3rlpy": d3rlpy.__version__,
        "hparams": hparams(spec),
    })
    atomic_write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return PretrainResult(spec.name, str(ckpt), meta, skipped=False)


class StatusLine:
    """Periodic one-line progress on stderr, for where a bar cannot draw (Ray
    workers, logs): ``[desc] done/total (pct) elapsed`` every ``interval`` s."""

    def __init__(self, total: int, desc: str, interval: float = 30.0) -> None:
        self.total, self.desc, self.interval = total, desc, interval
        self.n = 0
        self.t0 = self.last = time.perf_counter()

    def update(self, k: int = 1) -> None:
        self.n += k
        now = time.perf_counter()
        if now - self.last >= self.interval:
            self.last = now
            print(f"[{self.desc}] {self.n}/{self.total} ({100 * self.n / max(1, self.total):.0f}%) "
                  f"{now - self.t0:.0f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def progress_bar(total: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar on an interactive stderr, periodic status lines otherwise, or None."""
    if not enabled:
        return None
    if not sys.stderr.isatty():
        return StatusLine(total, desc)
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, mininterval=1.0, leave=True)

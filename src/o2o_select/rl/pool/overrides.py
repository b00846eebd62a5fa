"""Candidate overrides turned into a checked d3rlpy config.

d3rlpy's decoder coerces or silently drops wrong values; the checks here refuse
them with a message that names the field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from o2o_select.core.checks import MAX_HIDDEN_UNITS, check_hidden_sizes
from o2o_select.core.errors import O2OError
from o2o_select.rl.pool.registry import resolve_algo

#: Override keys that are not config fields: shorthands expanded by us.
SHORTHANDS = ("hidden_units",)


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


#: Largest hidden layer a candidate network may ask for (``core.checks``'s bound).
MAX_HIDDEN = MAX_HIDDEN_UNITS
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
        try:
            check_hidden_sizes(hidden, "hidden_units", error=O2OError)
        except O2OError as e:
            raise FieldError("hidden_units", str(e).removeprefix("hidden_units: ")) from None
        for k in ser:
            if k.endswith("encoder_factory"):
                out[k] = {"type": "vector", "params": {"hidden_units": list(hidden)}}
    for k, v in overrides.items():
        if k in SHORTHANDS:
            continue
        if k not in ser:
            raise FieldError(k, "unknown config field")
        try:
            if isinstance(ser[k], dict) and "type" in ser[k]:
                out[k] = _factory_value(v)
                if "hidden_units" in out[k]["params"]:  # an encoder's layers: bounded as well
                    check_hidden_sizes(
                        out[k]["params"]["hidden_units"], "hidden_units", error=O2OError
                    )
            else:
                _check_scalar(getattr(cfg_cls(), k), v)
                _check_range(k, v)
                out[k] = v
        except (ValueError, O2OError) as e:
            raise FieldError(k, str(e)) from None
    return out


class FieldError(Exception):
    """An override problem, tagged with its field (callers add file and candidate)."""

    def __init__(self, field_name: str, msg: str) -> None:
        super().__init__(msg)
        self.field_name = field_name
        self.msg = msg


def make_config(algo: str, overrides: Mapping[str, Any]) -> Any:
    """Build the d3rlpy config; raises :class:`FieldError` naming the bad field."""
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
                raise FieldError(k, f"unknown type {v['type']!r}") from None
            except Exception as e:
                raise FieldError(k, str(e)) from None
            known = (
                {f.name for f in dataclasses.fields(obj)}
                if dataclasses.is_dataclass(obj)
                else set()
            )
            bad = set(v["params"]) - known
            if bad:
                raise FieldError(k, f"unknown parameter(s) {sorted(bad)} of type {v['type']!r}")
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
            raise FieldError(k, f"{type(e).__name__}: {e}") from None
    raise FieldError("?", "the overrides do not form a valid config together")

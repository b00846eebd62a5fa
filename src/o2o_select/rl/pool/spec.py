"""Candidate specs: a d3rlpy algorithm name plus config overrides, and the paper's grid.

A :class:`CandidateSpec` is plain JSON so it can travel in result files and to
Ray workers.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from o2o_select.core.checks import is_positive_int
from o2o_select.core.errors import O2OError
from o2o_select.rl.pool.overrides import FieldError, make_config
from o2o_select.rl.pool.registry import PAPER_ALGOS, config_fields, resolve_algo

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]*$")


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


def validate_spec(spec: CandidateSpec, where: str = "") -> None:
    """Raise :class:`O2OError` if the spec's name, algorithm or overrides are unusable."""
    at = f"{where}: " if where else ""
    if not isinstance(spec.name, str) or len(spec.name) > 100 or not _NAME_RE.fullmatch(spec.name):
        raise O2OError(
            f"{at}candidate name {spec.name!r} must match {_NAME_RE.pattern} (it names a folder)"
        )
    try:
        name, _ = resolve_algo(spec.algo)
    except O2OError as e:
        raise O2OError(f"{at}candidate {spec.name!r}: {e}") from None
    try:
        json.dumps(spec.overrides)
    except (TypeError, ValueError) as e:
        raise O2OError(
            f"{at}candidate {spec.name!r}: overrides are not JSON-serialisable ({e})"
        ) from None
    try:
        make_config(name, spec.overrides)
    except FieldError as e:
        raise O2OError(f"{at}candidate {spec.name!r}: field {e.field_name!r}: {e.msg}") from None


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
                specs.append(
                    grid_spec(
                        name,
                        "half" if bs_half else "default",
                        "half" if lr_half else "default",
                        overrides or {},
                    )
                )
    return specs


def grid_spec(algo: str, bs: Any, lr: Any, overrides: Mapping[str, Any]) -> CandidateSpec:
    """One grid point; ``bs``/``lr`` are "default", "half" or a number."""
    defaults = config_fields(algo)
    ov: dict[str, Any] = copy.deepcopy(dict(overrides))
    if bs == "default":
        bs_val = int(ov.get("batch_size", defaults["batch_size"]))
    elif bs == "half":
        bs_val = max(1, int(ov.get("batch_size", defaults["batch_size"])) // 2)
        ov["batch_size"] = bs_val
    elif is_positive_int(bs):
        bs_val = ov["batch_size"] = bs
    else:
        raise O2OError(
            f"grid batch_size entry {bs!r} must be 'default', 'half' or a positive integer"
        )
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
        raise O2OError(
            f"grid learning_rate entry {lr!r} must be 'default', 'half' or a positive number"
        )
    return CandidateSpec(f"{algo}-bs{bs_val}-lr{lr_tag}", algo, ov)

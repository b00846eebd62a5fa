"""Pool files: candidate specs read from JSON or TOML (lists, tables, grids) and written as JSON."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from o2o_select.core.checks import check_depth
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text, read_input_bytes
from o2o_select.rl.pool.registry import PAPER_ALGOS, resolve_algo
from o2o_select.rl.pool.spec import CandidateSpec, grid_spec, validate_spec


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
    if p.suffix.lower() not in (".json", ".toml"):
        raise O2OError(f"{p}: pool files must end in .json or .toml")
    raw = read_input_bytes(p, "pool file")
    try:
        if p.suffix.lower() == ".json":
            data: Any = json.loads(raw)
        else:
            data = tomllib.loads(raw.decode("utf-8"))
    except RecursionError:
        raise O2OError(f"{p}: not valid {p.suffix[1:].upper()}: nested too deeply") from None
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise O2OError(f"{p}: not valid {p.suffix[1:].upper()}: {e}") from None
    check_depth(data, str(p))
    entries: list[Any]
    if isinstance(data, list):
        entries = data
    elif isinstance(data, dict):
        unknown = set(data) - {"candidates", "grid"}
        if unknown:
            raise O2OError(
                f"{p}: unknown top-level key(s) {sorted(unknown)}; "
                "expected 'candidates' and/or 'grid'"
            )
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
                    out.append(grid_spec(name, bs, lr, ov))
                except O2OError as err:
                    raise O2OError(f"{p}: grid {k}: {err}") from None
    return out


def save_pool_file(specs: Iterable[CandidateSpec], path: str | Path) -> None:
    """Write specs as a JSON pool file (``load_pool_file`` reads it back)."""
    atomic_write_text(Path(path), json.dumps([s.to_dict() for s in specs], indent=2) + "\n")

"""Typed configuration tables: frozen dataclasses from and to TOML.

Every stage's settings are a frozen dataclass whose field defaults are the
only place a default lives.  A TOML table (or a JSON object, or the options
given on a command line) becomes that dataclass through :func:`from_table`,
which refuses an unknown key or a value of the wrong type in one line naming
the table and the key (``[online] budget: ...``); range checks stay in each
dataclass's ``__post_init__``.  A field whose type is itself a config dataclass
is a nested table (``[online.forecast]``: ``OnlineConfig.forecast``), read,
defaulted, merged and written the same way.  :func:`to_toml` writes tables back, so
``o2o config show`` prints what a run would use and the file it prints loads
unchanged.

Hand-written on purpose: cattrs and dacite structure dataclasses too, but
report bad input as exception groups or nested paths, not the one-line,
key-naming refusal every ``o2o`` command gives.  TOML parsing (``tomllib``)
and writing (``tomli_w``) are the libraries'.
"""

from __future__ import annotations

import tomllib
import types
import typing
from dataclasses import MISSING, Field, fields, is_dataclass
from pathlib import Path
from typing import Any

import tomli_w

from o2o_select.core.checks import check_depth, is_int
from o2o_select.core.errors import ConfigError, O2OError
from o2o_select.core.fsutil import read_input_bytes

__all__ = [
    "ConfigError",
    "convert",
    "field_default",
    "from_table",
    "defaults_of",
    "load_toml",
    "merge",
    "nested_class",
    "table_of",
    "to_toml",
    "where",
]


def where(table: str, key: str) -> str:
    """How a message names a key: ``[table] key``."""
    return f"[{table}] {key}"


def _optional(tp: Any) -> tuple[Any, bool]:
    """``(inner type, allows None)`` of a field type such as ``int | None``."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]), True  # noqa: UP007
    return tp, False


def nested_class(tp: Any) -> type | None:
    """The config dataclass a field of type ``tp`` holds as a nested table (else ``None``)."""
    return tp if isinstance(tp, type) and is_dataclass(tp) else None


#: Field metadata that keeps a field out of config files (``field(metadata=CODE_ONLY)``):
#: an object only Python can build (``RepairedConfig.forecaster``, a ``Forecaster``).
CODE_ONLY = {"config": False}


def configurable(f: Field[Any]) -> bool:
    """Whether a dataclass field is a config-file key (not marked :data:`CODE_ONLY`)."""
    return bool(f.metadata.get("config", True))


def _plain(v: Any) -> Any:
    """A default as a table value: tuples as lists, a nested config dataclass as its table."""
    if is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in fields(v) if configurable(f)}
    return list(v) if isinstance(v, tuple) else v


def _scalar(tp: Any, v: Any, at: str, positive_ints: bool) -> Any:
    if tp is bool:
        if not isinstance(v, bool):
            raise ConfigError(f"{at}: must be true or false, got {v!r}")
        return v
    if tp is int:
        if positive_ints and not is_int(v, 1):
            raise ConfigError(f"{at}: must be a positive integer, got {v!r}")
        if not is_int(v):
            raise ConfigError(f"{at}: must be an integer, got {v!r}")
        return v
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{at}: must be a number, got {v!r}")
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise ConfigError(f"{at}: must be a string, got {v!r}")
        return v
    raise ConfigError(f"{at}: internal: unsupported field type {tp!r}")  # pragma: no cover


def convert(tp: Any, v: Any, at: str, *, positive_ints: bool = False) -> Any:
    """``v`` as a value of field type ``tp`` (lists become tuples), or a one-line refusal.

    Parameters
    ----------
    tp
        The field's type: ``int``, ``float``, ``str``, ``bool``, ``tuple[X, ...]``,
        any of them ``| None``.
    v
        The value read from TOML, JSON or a command line.
    at
        The key's name in messages (``[table] key``).
    positive_ints
        Integers (and integer list entries) must be at least 1.
    """
    inner, nullable = _optional(tp)
    if v is None:
        if nullable:
            return None
        raise ConfigError(f"{at}: must be set (no null)")
    if typing.get_origin(inner) is tuple:
        item = typing.get_args(inner)[0]
        if not isinstance(v, list | tuple) or not v:
            name = {int: "integers", str: "strings", float: "numbers"}.get(item, "values")
            raise ConfigError(f"{at}: must be a non-empty list of {name}, got {v!r}")
        out = []
        for x in v:
            try:
                out.append(_scalar(item, x, at, positive_ints))
            except ConfigError as e:
                raise ConfigError(f"{at}: entries {str(e).split(': ', 1)[1]}") from None
        if item is str and len(set(out)) != len(out):
            raise ConfigError(f"{at}: has duplicates: {list(v)!r}")
        return tuple(out)
    return _scalar(inner, v, at, positive_ints)


def field_default(f: Field[Any]) -> Any:
    """A dataclass field's default (``MISSING`` when the field is required)."""
    if f.default_factory is not MISSING:
        return f.default_factory()
    return f.default


def from_table(
    cls: type,
    raw: Any,
    table: str,
    *,
    positive_ints: bool = False,
    skip: tuple[str, ...] = (),
    extra: dict[str, Any] | None = None,
) -> Any:
    """``cls(**raw)`` with every key checked against ``cls``'s fields and types.

    Parameters
    ----------
    cls
        A dataclass whose fields have the types :func:`convert` knows.
    raw
        A mapping of key to value (a parsed TOML table).
    table
        The table's name in messages.
    positive_ints
        Every integer must be at least 1 (the experiment configs' rule).
    skip
        Fields not settable from a table.
    extra
        Keyword arguments for ``cls`` beside the table's (e.g. a skipped field).

    A field whose type is a dataclass is read from a nested table with the
    same rules, and named ``[table.key] ...`` in messages.

    Raises
    ------
    ConfigError
        An unknown key, a missing required key or a value of the wrong type,
        naming ``[table] key``.
    O2OError
        The dataclass's own refusal, its message prefixed with ``[table]``.
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"[{table}]: must be a table, got {type(raw).__name__}")
    hints = typing.get_type_hints(cls)
    flds = {f.name: f for f in fields(cls) if f.name not in skip and configurable(f)}
    kw: dict[str, Any] = {}
    for key, v in raw.items():
        if key not in flds and key in {f.name for f in fields(cls) if not configurable(f)}:
            raise ConfigError(
                f"{where(table, key)}: not a config-file key (set in Python only); "
                f"known: {', '.join(flds)}"
            )
        if key not in flds:
            raise ConfigError(f"{where(table, key)}: unknown key; known: {', '.join(flds)}")
        sub = nested_class(hints[key])
        if sub is not None:
            kw[key] = from_table(sub, v, f"{table}.{key}", positive_ints=positive_ints)
        else:
            kw[key] = convert(hints[key], v, where(table, key), positive_ints=positive_ints)
    for name, f in flds.items():
        if name not in kw and field_default(f) is MISSING:
            raise ConfigError(f"{where(table, name)}: missing (required)")
    try:
        return cls(**kw, **(extra or {}))
    except O2OError as e:  # the dataclass's own range checks: name the table too
        msg = str(e)
        if msg.startswith("["):
            raise
        raise type(e)(f"[{table}] {msg}") from None


def defaults_of(cls: type, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """A config dataclass's keys and defaults as a table (required keys as ``None``).

    A nested config dataclass's default is written as its own table.
    """
    out: dict[str, Any] = {}
    for f in fields(cls):
        if f.name in skip or not configurable(f):
            continue
        v = field_default(f)
        out[f.name] = None if v is MISSING else _plain(v)
    return out


def merge(raw: dict[str, Any], overrides: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``raw`` with each ``overrides[table][key]`` put in place (tables made when missing).

    Nested tables merge key by key too: ``{"online": {"forecast": {"quantile": 90}}}``
    sets one key of ``[online.forecast]`` and keeps the file's others.
    """
    out = dict(raw)
    for table, keys in overrides.items():
        if keys:
            base = out.get(table, {})
            out[table] = _merge_table(base if isinstance(base, dict) else {}, keys)
    return out


def _merge_table(base: dict[str, Any], keys: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in keys.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge_table(out[k], v)
        elif not (isinstance(v, dict) and not v):  # an empty nested override sets nothing
            out[k] = v
    return out


def table_of(obj: Any) -> dict[str, Any]:
    """A config dataclass's fields as a plain table (tuples as lists, nested tables kept)."""
    if not is_dataclass(obj) or isinstance(obj, type):
        raise TypeError(f"not a dataclass instance: {obj!r}")
    return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj) if configurable(f)}


def to_toml(tables: dict[str, Any], notes: dict[str, str] | None = None) -> str:
    """TOML text of ``tables`` (``{"offline": {...}, "strategy": {"cover": {...}}}``).

    TOML has no null: a key whose value is ``None`` is written as a comment
    (``# key = ...  (<note>)``), so the file loads back to the same config.
    ``notes`` maps ``table.key`` to what an unset key means there.
    """
    notes = notes or {}
    lines: list[str] = []

    def emit(name: str, table: dict[str, Any]) -> None:
        """Append table ``name`` (its scalars, ``None`` ones as comments), then its subtables."""
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        subtables = {k: v for k, v in table.items() if isinstance(v, dict)}
        if scalars or not subtables:
            lines.append(f"[{name}]")
            for k, v in scalars.items():
                if v is None:
                    note = notes.get(f"{name}.{k}", "unset: the default")
                    lines.append(f"# {k} = ...  ({note})")
                elif isinstance(v, list) and v and not isinstance(v[0], dict):
                    # inline (tomli_w spreads every array over lines)
                    items = ", ".join(tomli_w.dumps({"x": e}).split("=", 1)[1].strip() for e in v)
                    lines.append(f"{tomli_w.dumps({k: 0}).split('=', 1)[0].strip()} = [{items}]")
                else:
                    lines.append(tomli_w.dumps({k: v}).rstrip("\n"))
            lines.append("")
        for k, v in subtables.items():
            emit(f"{name}.{k}", v)

    for name, table in tables.items():
        emit(name, table)
    return "\n".join(lines)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, refusing an unreadable or invalid one in one line naming it."""
    p = Path(path)
    try:
        text = read_input_bytes(p, "config").decode("utf-8")
        return check_depth(tomllib.loads(text), str(p))
    except O2OError as e:
        raise ConfigError(str(e)) from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML (nested too deeply)") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{p}: not valid TOML ({e})") from None

"""JSON encoding of the values that sneak into records.

Those are numpy scalars and arrays, paths and dataclasses.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np


def json_default(o: Any) -> Any:
    """``default=`` hook of :func:`json.dumps`: plain JSON for numpy values, paths and dataclasses.

    Parameters
    ----------
    o
        An object :mod:`json` cannot encode itself.

    Returns
    -------
    Any
        ``o.item()`` of a numpy scalar, ``o.tolist()`` of an array, ``str`` of
        a path, :func:`dataclasses.asdict` of a dataclass instance.

    Raises
    ------
    TypeError
        For any other object (as :mod:`json` expects of the hook).
    """
    try:
        return numpy_default(o)
    except TypeError:
        pass
    if isinstance(o, Path):
        return str(o)
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def numpy_default(o: Any) -> Any:
    """The strict hook of files that are a contract (curve banks): numpy values only.

    A path or a dataclass in a bank's ``extra`` is refused rather than written in
    a shape no reader expects.

    Raises
    ------
    TypeError
        For anything but a numpy scalar or array.
    """
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def refuse_constant(name: str) -> Any:
    """``parse_constant=`` hook of :func:`json.loads`: ``NaN`` / ``Infinity`` are not JSON.

    Raises
    ------
    ValueError
        Always, naming the constant (strict JSON has no non-finite numbers).
    """
    raise ValueError(f"{name} is not a JSON number")


def load_json_text(text: str | bytes, where: str, *, strict: bool = False) -> Any:
    """Parse JSON ``text``, refusing bad input in one line naming ``where``.

    Parameters
    ----------
    text
        The JSON document.
    where
        What to name in the error (a file, a file and a line).
    strict
        Refuse ``NaN`` / ``Infinity`` (which :mod:`json` accepts by default).

    Raises
    ------
    O2OError
        Not JSON, not UTF-8, ``NaN`` with ``strict``, or nested too deeply
        (Python's parser recurses: ``[[[[...]]]]`` would end in ``RecursionError``).
    """
    from o2o_select.core.errors import O2OError

    try:
        if strict:
            return json.loads(text, parse_constant=refuse_constant)
        return json.loads(text)
    except RecursionError:
        raise O2OError(f"{where}: cannot read: JSON nested too deeply") from None
    except UnicodeDecodeError as e:
        raise O2OError(f"{where}: cannot read: not UTF-8 text ({e.reason})") from None
    except json.JSONDecodeError as e:
        raise O2OError(
            f"{where}: cannot read: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from None
    except ValueError as e:  # refuse_constant
        raise O2OError(f"{where}: cannot read: {e}") from None


def nulls_for_non_finite(obj: Any) -> Any:
    """``obj`` with every NaN / infinite float (numpy's too) replaced by ``None``.

    What :func:`dumps_strict` writes: ``NaN`` is not JSON (``json.dumps`` writes it
    by default, and strict readers -- ``jq``, browsers -- refuse the file).
    """
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: nulls_for_non_finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [nulls_for_non_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return nulls_for_non_finite(obj.tolist())
    return obj


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """Strict JSON of ``obj``: a non-finite number (undefined, e.g. a spread of one) is ``null``.

    Parameters
    ----------
    obj
        What to write; dataclasses and paths need a ``default=`` hook in ``kwargs``.
    **kwargs
        Passed to :func:`json.dumps` (``indent``, ``default``, ...).
    """
    return json.dumps(nulls_for_non_finite(obj), allow_nan=False, **kwargs)

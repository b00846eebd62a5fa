"""JSON encoding of the values that sneak into records.

Those are numpy scalars and arrays, paths and dataclasses.
"""

from __future__ import annotations

import dataclasses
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

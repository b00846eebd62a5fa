"""Argument checks shared by every layer: integers that are not bools, positive counts."""

from __future__ import annotations

from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError


def is_int(value: Any, minimum: int | None = None, *, numpy_ints: bool = False) -> bool:
    """Whether ``value`` is an integer (a bool is not) of at least ``minimum``.

    Parameters
    ----------
    value
        Anything.
    minimum
        Smallest accepted value; ``None`` accepts every integer.
    numpy_ints
        Accept numpy integer scalars too, not only Python ``int``.

    Returns
    -------
    bool
        ``True`` when ``value`` passes.
    """
    kinds = (int, np.integer) if numpy_ints else int
    if isinstance(value, bool) or not isinstance(value, kinds):
        return False
    return minimum is None or bool(value >= minimum)


def is_positive_int(value: Any, *, numpy_ints: bool = False) -> bool:
    """Whether ``value`` is an integer (not a bool) of at least 1; see :func:`is_int`."""
    return is_int(value, 1, numpy_ints=numpy_ints)


def check_positive_int(value: Any, what: str, *, error: type[O2OError] = O2OError) -> int:
    """Return ``value`` if it is a positive integer, else raise ``error``.

    Parameters
    ----------
    value
        The value to check (a bool is refused).
    what
        Its name in the message: ``"<what> must be a positive integer, got <value!r>"``.
    error
        The exception class to raise.

    Raises
    ------
    O2OError
        (or ``error``) If ``value`` is not an ``int`` of at least 1.
    """
    if not is_positive_int(value):
        raise error(f"{what} must be a positive integer, got {value!r}")
    return value

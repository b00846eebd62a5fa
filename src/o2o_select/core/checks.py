"""Argument checks shared by every layer: integers that are not bools, positive counts."""

from __future__ import annotations

from typing import Any

import numpy as np

from o2o_select.core.errors import ConfigError, O2OError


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


#: Seeds are below 2^31: numpy, torch and d3rlpy take 32-bit seeds, and a run adds
#: per-candidate offsets (``seed + k``) that must stay below 2^32.
MAX_SEED = 2**31


def check_seed(value: Any, what: str, *, error: type[O2OError] = O2OError) -> int:
    """Return ``value`` if it is an integer in ``[0, MAX_SEED)``, else refuse it naming ``what``.

    Raises
    ------
    O2OError
        (or ``error``) One line naming ``what`` and the value.
    """
    if not is_int(value, 0) or value >= MAX_SEED:
        raise error(f"{what} must be an integer in [0, 2^31), got {value!r}")
    return int(value)


#: How deeply an input document (config, pool, bank, records) may nest.  The real
#: formats need at most 8 levels; far below Python's recursion limit, so code
#: that walks a document recursively never ends in ``RecursionError``.
MAX_DEPTH = 64


def check_depth(doc: Any, where: str, limit: int = MAX_DEPTH) -> Any:
    """Return ``doc`` if its lists and dicts nest at most ``limit`` deep, else refuse it.

    Walked without recursion, so any depth is measured safely.

    Raises
    ------
    O2OError
        One line naming ``where`` and the limit.
    """
    stack = [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict | list):
            if depth > limit:
                raise O2OError(f"{where}: nested more than {limit} levels deep; refused")
            items = node.values() if isinstance(node, dict) else node
            stack.extend((v, depth + 1) for v in items if isinstance(v, dict | list))
    return doc


#: Bounds of a network's hidden layers (``hidden_units``, ``sac_hidden``, ``fqe_hidden``):
#: at most this many layers, each at most this wide, and at most this many weights
#: between consecutive hidden layers (two layers of 4096 units).  The paper's networks
#: are two layers of 256; past these bounds a run only ever ends in an allocation failure.
MAX_HIDDEN_LAYERS = 16
MAX_HIDDEN_UNITS = 4096
MAX_HIDDEN_WEIGHTS = 4096 * 4096


def check_hidden_sizes(value: Any, what: str, *, error: type[O2OError] = ConfigError) -> Any:
    """Return ``value`` if it is a usable list of hidden-layer sizes, else refuse it.

    Parameters
    ----------
    value
        A non-empty list or tuple of positive integers.
    what
        The field's name in the message (``"[pool] hidden_units"``).
    error
        The exception class to raise.

    Raises
    ------
    O2OError
        (or ``error``) One line naming ``what``: not a list of positive integers, more
        than :data:`MAX_HIDDEN_LAYERS` layers, a layer wider than
        :data:`MAX_HIDDEN_UNITS`, or more than :data:`MAX_HIDDEN_WEIGHTS` weights
        between the hidden layers.
    """
    shown = repr(value)[:60]  # one line whatever the value holds
    if (
        not isinstance(value, list | tuple)
        or not value
        or not all(is_positive_int(h) for h in value)
    ):
        raise error(f"{what}: expected a non-empty list of positive integers, got {shown}")
    if len(value) > MAX_HIDDEN_LAYERS:
        raise error(f"{what}: at most {MAX_HIDDEN_LAYERS} hidden layers, got {len(value)}")
    if max(value) > MAX_HIDDEN_UNITS:
        raise error(f"{what}: a layer has at most {MAX_HIDDEN_UNITS} units, got {max(value)}")
    weights = sum(a * b for a, b in zip(value[:-1], value[1:], strict=True))
    if weights > MAX_HIDDEN_WEIGHTS:
        raise error(
            f"{what}: {weights:,} weights between the hidden layers, at most "
            f"{MAX_HIDDEN_WEIGHTS:,} (e.g. two layers of {MAX_HIDDEN_UNITS})"
        )
    return value

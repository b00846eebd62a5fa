"""One ``o2o_select`` logger, on the shape of ``optuna/logging.py``.

Long work (offline stage, bank building, live runs, experiments) reports its
progress as ``INFO`` records of child loggers (``o2o_select.experiments.
live_run``, ...).  By default they go to the standard error stream as bare
lines, as they always have; :func:`set_verbosity` (or a :func:`verbosity`
block) raises or lowers the threshold, :func:`disable_default_handler` hands
the records to the application's own logging configuration.  What a quiet run
still shows (a stage rebuilt, a bank left out) is logged as ``WARNING``.
Progress bars (tqdm) are drawn only where :func:`progress_enabled`; Ray
workers run at the verbosity of the process that sent them their task.

Examples
--------
>>> import logging, o2o_select.logging as o2o_logging
>>> o2o_logging.set_verbosity(logging.WARNING)   # silence progress lines
>>> o2o_logging.get_verbosity() == logging.WARNING
True
>>> o2o_logging.set_verbosity(logging.INFO)
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
from collections.abc import Iterator
from typing import Any

_ROOT = "o2o_select"
_lock = threading.Lock()
_default_handler: logging.Handler | None = None


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """A handler that writes to whatever ``sys.stderr`` is *now*.

    ``logging.StreamHandler(sys.stderr)`` keeps the stream it was made with, so
    a redirected or captured ``sys.stderr`` (pytest's ``capsys``, a notebook)
    would miss the lines; the ``print(..., file=sys.stderr)`` this replaces
    never did.
    """

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass  # always the current sys.stderr


def _configure() -> logging.Logger:
    global _default_handler
    root = logging.getLogger(_ROOT)
    with _lock:
        if _default_handler is None:
            _default_handler = _StderrHandler()
            _default_handler.setFormatter(logging.Formatter("%(message)s"))
            root.addHandler(_default_handler)
            root.setLevel(logging.INFO)
            root.propagate = False
    return root


def get_logger(name: str) -> logging.Logger:
    """The logger ``name`` (a module's ``__name__``), under the ``o2o_select`` logger.

    Raises
    ------
    ValueError
        If ``name`` is not ``o2o_select`` or below it.
    """
    if name != _ROOT and not name.startswith(_ROOT + "."):
        raise ValueError(f"logger {name!r} is not under {_ROOT!r}")
    _configure()
    return logging.getLogger(name)


def set_verbosity(level: int) -> None:
    """Set the ``o2o_select`` logger's threshold (``logging.INFO`` by default)."""
    _configure().setLevel(level)


def get_verbosity() -> int:
    """The ``o2o_select`` logger's threshold."""
    return _configure().getEffectiveLevel()


def progress_enabled() -> bool:
    """Whether progress is shown: the ``o2o_select`` logger passes ``INFO`` records.

    Long work that draws a progress bar (tqdm) rather than logging lines asks
    this, so ``set_verbosity(logging.WARNING)`` hides the bars too.
    """
    return _configure().isEnabledFor(logging.INFO)


@contextlib.contextmanager
def verbosity(level: int | None) -> Iterator[None]:
    """Set the ``o2o_select`` logger's threshold inside a ``with`` block, then restore it.

    ``None`` leaves it as it is (``verbosity(logging.WARNING if quiet else None)``).

    Examples
    --------
    >>> import logging, o2o_select.logging as o2o_logging
    >>> with o2o_logging.verbosity(logging.WARNING):
    ...     o2o_logging.progress_enabled()
    False
    >>> o2o_logging.progress_enabled()
    True
    """
    root = _configure()
    before = root.level
    if level is not None:
        root.setLevel(level)
    try:
        yield
    finally:
        root.setLevel(before)


def disable_default_handler() -> None:
    """Stop writing to stderr; records propagate to the root logger instead."""
    root = _configure()
    if _default_handler is not None:
        root.removeHandler(_default_handler)
    root.propagate = True


def enable_default_handler() -> None:
    """Write to stderr again (the default)."""
    root = _configure()
    if _default_handler is not None and _default_handler not in root.handlers:
        root.addHandler(_default_handler)
    root.propagate = False

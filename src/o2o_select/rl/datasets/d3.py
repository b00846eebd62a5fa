"""d3rlpy glue for datasets: a quiet import and the action scaler an env's bounds need."""

from __future__ import annotations

import contextlib
import io
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError


def import_d3rlpy() -> Any:
    """Import d3rlpy quietly and lower its structlog output to errors only.

    d3rlpy imports the legacy ``gym`` package, which prints a deprecation
    banner on stderr; that would pollute every CLI command's output.
    """
    with contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy
    import logging

    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    return d3rlpy


def action_scaler_for(env_or_space: Any) -> Any:
    """A ``MinMaxActionScaler`` for an env (or its ``Box`` action space), or ``None``.

    d3rlpy's policies emit actions in [-1, 1]; envs with other bounds (Pendulum:
    ±2) need the scaler so that ``predict``/``sample_action`` return env units.

    Raises
    ------
    O2OError
        If a bound is infinite (no squashing policy can cover it).
    """
    space = getattr(env_or_space, "action_space", env_or_space)
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise O2OError(f"action space {space} has infinite bounds; a bounded Box is needed")
    if np.allclose(low, -1.0) and np.allclose(high, 1.0):
        return None
    d3rlpy = import_d3rlpy()
    return d3rlpy.preprocessing.MinMaxActionScaler(
        minimum=low.astype(np.float32), maximum=high.astype(np.float32)
    )

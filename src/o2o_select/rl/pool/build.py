"""A spec's d3rlpy config and algorithm, with networks built for an env, dataset or shapes."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.rl.pool.overrides import make_config
from o2o_select.rl.pool.registry import quiet_d3rlpy, resolve_algo
from o2o_select.rl.pool.spec import CandidateSpec, validate_spec

ActionBounds = tuple[Sequence[float], Sequence[float]]


def spec_config(spec: CandidateSpec, action_bounds: ActionBounds | None = None) -> Any:
    """The d3rlpy config of ``spec``.

    With ``action_bounds`` not all ±1 (and no ``action_scaler`` override) a
    ``MinMaxActionScaler`` with those bounds is added: d3rlpy policies act in
    [-1, 1].
    """
    from d3rlpy.preprocessing import MinMaxActionScaler

    validate_spec(spec)
    cfg = make_config(resolve_algo(spec.algo)[0], spec.overrides)
    if action_bounds is not None and "action_scaler" not in spec.overrides:
        low = np.asarray(action_bounds[0], dtype=np.float64).ravel()
        high = np.asarray(action_bounds[1], dtype=np.float64).ravel()
        if low.shape != high.shape or not np.all(np.isfinite(low)) or not np.all(np.isfinite(high)):
            raise O2OError(f"action bounds must be finite and of equal shape, got {low} / {high}")
        if not (np.allclose(low, -1.0) and np.allclose(high, 1.0)):
            cfg = dataclasses.replace(
                cfg, action_scaler=MinMaxActionScaler(minimum=low, maximum=high)
            )
    return cfg


def hparams(spec: CandidateSpec) -> dict[str, Any]:
    """Resolved batch size and learning rates of ``spec`` (for reports and banks)."""
    cfg = spec_config(spec)
    out: dict[str, Any] = {"batch_size": cfg.batch_size}
    lrs = {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(cfg)
        if f.name.endswith("learning_rate")
    }
    if "actor_learning_rate" in lrs:
        out["learning_rate"] = lrs["actor_learning_rate"]
    out.update(lrs)
    if "hidden_units" in spec.overrides:
        out["hidden_units"] = list(spec.overrides["hidden_units"])
    return out


def env_action_bounds(env: Any) -> tuple[list[float], list[float]]:
    """``(low, high)`` of a gymnasium env's Box action space."""
    return env.action_space.low.astype(float).tolist(), env.action_space.high.astype(float).tolist()


def build_algo(
    spec: CandidateSpec,
    env_or_shapes: Any,
    seed: int,
    device: str = "cpu:0",
    action_bounds: ActionBounds | None = None,
) -> Any:
    """A d3rlpy algorithm for ``spec`` with its networks built.

    Parameters
    ----------
    env_or_shapes
        A gymnasium env (shapes and action bounds taken from it), a d3rlpy
        dataset (``ReplayBuffer``; scalers are fitted on it), or
        ``(observation_shape, action_size)``.
    seed
        Seeds d3rlpy (``random``, numpy, torch) before the weights are drawn.
    action_bounds
        ``(low, high)`` when not given by an env; see :func:`spec_config`.
    """
    quiet_d3rlpy()
    import d3rlpy
    from d3rlpy.algos.utility import build_scalers_with_env, build_scalers_with_transition_picker
    from d3rlpy.dataset import ReplayBufferBase

    is_env = hasattr(env_or_shapes, "action_space") and hasattr(env_or_shapes, "step")
    if is_env and action_bounds is None:
        action_bounds = env_action_bounds(env_or_shapes)
    cfg = spec_config(spec, action_bounds)
    d3rlpy.seed(int(seed))
    algo = cfg.create(device=device)
    if is_env:
        build_scalers_with_env(algo, env_or_shapes)
        algo.build_with_env(env_or_shapes)
    elif isinstance(env_or_shapes, ReplayBufferBase):
        build_scalers_with_transition_picker(algo, env_or_shapes)
        algo.build_with_dataset(env_or_shapes)
    else:
        try:
            obs_shape, action_size = env_or_shapes
            obs_shape = tuple(int(s) for s in obs_shape)
            action_size = int(action_size)
        except (TypeError, ValueError):
            raise O2OError(
                "build_algo needs an env, a d3rlpy dataset or "
                f"(observation_shape, action_size), got {env_or_shapes!r}"
            ) from None
        for s in (algo.observation_scaler, algo.action_scaler, algo.reward_scaler):
            if s is not None and not s.built:
                raise O2OError(
                    f"candidate {spec.name!r}: {type(s).__name__} needs data to fit; "
                    "pass the dataset instead of shapes"
                )
        algo.create_impl(obs_shape, action_size)
    return algo

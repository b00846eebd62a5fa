"""Environment construction: any gymnasium continuous-control id, bullet envs included."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import sys
from collections.abc import Iterator
from typing import Any

from o2o_select.core.errors import O2OError

_BULLET_IMPORTED = False
#: A plain gymnasium id: ``[namespace/]Name[-vN]``.  gymnasium's ``module:Name``
#: form imports ``module`` -- any code on the path -- so it is refused.
_ENV_ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*(/[A-Za-z0-9][A-Za-z0-9_.\-]*)?")


def check_env_id(env_id: object) -> str:
    """Refuse anything but a plain registered-env id (no ``module:Name`` imports).

    Raises
    ------
    O2OError
        One line naming the id.
    """
    if not isinstance(env_id, str) or len(env_id) > 200 or not _ENV_ID_RE.fullmatch(env_id):
        raise O2OError(
            f"environment id {env_id!r} is not a plain gymnasium id like Pendulum-v1 "
            "(the module:Name form would import and run a module); register the env "
            "and pass its id"
        )
    return env_id


@contextlib.contextmanager
def quiet_c_stdout() -> Iterator[None]:
    """Silence writes to file descriptor 1 (pybullet's C code prints ``argv[0]=`` there).

    ``contextlib.redirect_stdout`` only catches Python-level prints; this
    swaps the descriptor itself so ``--json`` output stays parseable.
    """
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover - no fd 1 (embedded interpreters)
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _import_bullet() -> None:
    """Register ``*BulletEnv-v0`` ids (pybullet_envs_gymnasium), quietly, once."""
    global _BULLET_IMPORTED
    if _BULLET_IMPORTED:
        return
    try:
        # pybullet prints its build banner on import; keep stdout clean.
        with contextlib.redirect_stdout(io.StringIO()), quiet_c_stdout():
            import pybullet_envs_gymnasium  # noqa: F401
    except ImportError:  # pragma: no cover - optional at import time
        logging.getLogger(__name__).debug("pybullet_envs_gymnasium not installed")
    _BULLET_IMPORTED = True


def make_env(env_id: str, seed: int | None = None, **kwargs: Any) -> Any:
    """Make a gymnasium env by id; seed its reset and action space.

    Raises
    ------
    O2OError
        If the id is unknown or the action space is not continuous (``Box``).
    """
    import gymnasium as gym

    check_env_id(env_id)
    if "Bullet" in env_id:
        _import_bullet()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            env = gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise O2OError(f"unknown environment id {env_id!r}: {e}") from None
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise O2OError(
            f"environment {env_id!r} has a {type(env.action_space).__name__} action space; "
            "o2o-select needs continuous (Box) actions"
        )
    if seed is not None:
        with quiet_c_stdout():  # a bullet env's first reset prints on fd 1
            env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def env_shapes(env_id: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(observation_shape, action_shape)`` of ``env_id``."""
    env = make_env(env_id)
    try:
        return tuple(env.observation_space.shape), tuple(env.action_space.shape)
    finally:
        env.close()

"""Environment construction: any gymnasium continuous-control id, bullet envs included.

Besides a registered id, an env may be named by a *factory path*,
``package.module:factory`` (the ``uvicorn app:main`` convention): the module
is imported and ``factory(**kwargs)`` must return a gymnasium env.  That is
how ``o2o run --env`` reaches an env that is not registered.
"""

from __future__ import annotations

import contextlib
import importlib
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
#: A factory path: ``package.module:callable`` (identifiers only; gymnasium's
#: ``module:Name-v0`` form has a hyphen or version and stays refused).
_FACTORY_RE = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")


def is_factory_path(env_id: object) -> bool:
    """Whether ``env_id`` names an env factory (``package.module:factory``)."""
    return isinstance(env_id, str) and _FACTORY_RE.fullmatch(env_id) is not None


def check_env_id(env_id: object) -> str:
    """Refuse anything but a plain registered-env id or a factory path.

    gymnasium's own ``module:Name-v0`` form (which imports ``module`` as a side
    effect of looking up an id) is refused; a factory path
    (``package.module:factory``) is accepted: the user names the code to run.

    Raises
    ------
    O2OError
        One line naming the id.
    """
    if isinstance(env_id, str) and len(env_id) <= 200 and is_factory_path(env_id):
        return env_id
    if not isinstance(env_id, str) or len(env_id) > 200 or not _ENV_ID_RE.fullmatch(env_id):
        raise O2OError(
            f"environment id {env_id!r} is neither a plain gymnasium id like Pendulum-v1 "
            "nor a factory path like mypackage.envs:make_env"
        )
    return env_id


def _from_factory(path: str, **kwargs: Any) -> Any:
    """Import ``package.module:factory`` and call it; refuse in one line what fails."""
    import gymnasium as gym

    module, _, attr = path.partition(":")
    try:
        mod = importlib.import_module(module)
    except Exception as e:  # noqa: BLE001 - any import failure is the user's module's
        raise O2OError(
            f"env factory {path!r}: module {module!r} does not import "
            f"({type(e).__name__}: {e})".replace("\n", " ")
        ) from None
    factory = getattr(mod, attr, None)
    if not callable(factory):
        raise O2OError(f"env factory {path!r}: {module!r} has no callable {attr!r}")
    try:
        env = factory(**kwargs)
    except Exception as e:  # noqa: BLE001 - the factory is the user's code
        raise O2OError(
            f"env factory {path!r} raised {type(e).__name__}: {e}".replace("\n", " ")
        ) from None
    if not isinstance(env, gym.Env):
        raise O2OError(f"env factory {path!r} returned a {type(env).__name__}, not a gymnasium env")
    return env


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
    """Make a gymnasium env by id or factory path; seed its reset and action space.

    Raises
    ------
    O2OError
        If the id is unknown, the factory does not import or does not return
        an env, or the action space is not continuous (``Box``).
    """
    import gymnasium as gym

    check_env_id(env_id)
    if is_factory_path(env_id):
        env = _from_factory(env_id, **kwargs)
    else:
        if "Bullet" in env_id:
            _import_bullet()
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                env = gym.make(env_id, **kwargs)
        except gym.error.Error as e:
            raise O2OError(f"unknown environment id {env_id!r}: {e}") from None
    return checked_env(env, env_id, seed)


def checked_env(env: Any, label: str, seed: int | None = None) -> Any:
    """``env`` if its action space is continuous (``Box``), seeded when ``seed`` is given.

    Raises
    ------
    O2OError
        If the action space is not a ``Box`` (the env is closed).
    """
    import gymnasium as gym

    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise O2OError(
            f"environment {label!r} has a {type(env.action_space).__name__} action space; "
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

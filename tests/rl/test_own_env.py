"""Your own env: factory paths, env objects and factories, refused in one line when wrong."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("d3rlpy")

import o2o_select
from o2o_select.core.errors import O2OError
from o2o_select.rl.envs import make_env

MODULE = """
import gymnasium as gym
import numpy as np


class Point(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), -abs(float(action[0])), False, True, {}


def make(**kw):
    return Point()


def make_discrete(**kw):
    env = Point()
    env.action_space = gym.spaces.Discrete(2)
    return env


def not_an_env(**kw):
    return 3


def broken(**kw):
    raise RuntimeError("no robot attached")
"""


@pytest.fixture
def envmod(tmp_path, monkeypatch):
    (tmp_path / "o2o_own_envs.py").write_text(MODULE)
    (tmp_path / "o2o_bad_envs.py").write_text("import no_such_module_o2o\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "o2o_own_envs"
    for m in ("o2o_own_envs", "o2o_bad_envs"):
        sys.modules.pop(m, None)


def test_a_factory_path_makes_an_unregistered_env(envmod):
    env = make_env(f"{envmod}:make", seed=3)
    assert type(env).__name__ == "Point"
    obs, _ = env.reset()
    assert env.step(env.action_space.sample())[3] is True


@pytest.mark.parametrize(
    "path, needle",
    [
        ("o2o_bad_envs:make", "module 'o2o_bad_envs' does not import (ModuleNotFoundError"),
        ("o2o_own_envs:nothing", "'o2o_own_envs' has no callable 'nothing'"),
        ("o2o_own_envs:not_an_env", "returned a int, not a gymnasium env"),
        ("o2o_own_envs:broken", "raised RuntimeError: no robot attached"),
        ("o2o_own_envs:make_discrete", "has a Discrete action space"),
        ("o2o_own_envs:Point-v0", "neither a plain gymnasium id"),
    ],
)
def test_a_bad_factory_is_refused_in_one_line(envmod, path, needle):
    with pytest.raises(O2OError) as err:
        make_env(path)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.fixture(scope="module")
def tiny_models(pendulum_ds, tiny_spec):
    from o2o_select.rl.pool import build_algo

    env = make_env("Pendulum-v1", 0)
    return {
        "a": build_algo(tiny_spec("a", "IQL"), env, seed=0),
        "b": build_algo(tiny_spec("b", "TD3PlusBC"), env, seed=1),
    }


def _selection(tmp_path, models, env, **kw):
    args = dict(
        behavior_value=None,
        budget=200,
        finetune_steps=50,
        eval_steps=50,
        strategy="ft",
        dataset=kw.pop("dataset"),
        env=env,
        workdir=tmp_path / "c",
        ope={"a": 1.0, "b": 0.0},
    )
    args.update(kw)
    return o2o_select.create_selection(models, **args)


def test_d3rlpy_models_fine_tune_on_an_env_factory(tmp_path, tiny_models, pendulum_ds):
    made = []

    def factory():
        import gymnasium as gym

        made.append(1)
        return gym.make("Pendulum-v1", max_episode_steps=50)

    sel = _selection(tmp_path, tiny_models, factory, dataset=pendulum_ds)
    assert len(made) == 2  # a training env and an evaluation env
    res = sel.optimize()
    # FT fine-tunes the OPE-best candidate with the whole budget: 200 / 50 = 4 iterations.
    assert (res.name, res.checkpoint, res.spent) == ("a", 4, 200)
    assert sel.system is not None and sel.system.env_steps == 200
    assert (tmp_path / "c" / "a" / "ft_4.d3").is_file()


@pytest.mark.parametrize(
    "env, needle",
    [
        (lambda: 3, "returned a int, not a gymnasium env"),
        (42, "env must be a gymnasium id, a gymnasium env or a factory, got int"),
        ("NoSuchEnv-v9", "unknown environment id 'NoSuchEnv-v9'"),
    ],
)
def test_a_bad_env_for_d3rlpy_models_is_refused_in_one_line(
    tmp_path, tiny_models, pendulum_ds, env, needle
):
    with pytest.raises(O2OError) as err:
        _selection(tmp_path, tiny_models, env, dataset=pendulum_ds)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"dataset": None}, "dataset: needed when the candidates are d3rlpy models"),
        ({"workdir": None}, "workdir: needed"),
        ({"ope": {"a": 1.0}}, "ope: scores for ['a'], candidates are ['a', 'b']"),
        ({"ope": {"a": 1.0, "b": float("inf")}}, "ope['b']: inf is not a finite number"),
    ],
)
def test_bad_arguments_for_d3rlpy_models_are_refused(
    tmp_path, tiny_models, pendulum_ds, kw, needle
):
    kw.setdefault("dataset", pendulum_ds)
    with pytest.raises(O2OError) as err:
        _selection(tmp_path, tiny_models, "Pendulum-v1", **kw)
    assert needle in str(err.value)


def test_d3rlpy_models_resume_from_storage_as_if_never_stopped(tmp_path, tiny_models, pendulum_ds):
    import json

    def run(folder, stop_after=None):
        sel = _selection(
            folder, tiny_models, "Pendulum-v1", dataset=pendulum_ds, storage=folder / "s.jsonl"
        )
        n = 0
        while not isinstance(a := sel.ask(), o2o_select.Done):
            if n == stop_after:
                sel.close()
                return None
            sel.tell(a, sel.system.finetune_paid(a.candidate))
            n += 1
        return sel

    ref = run(tmp_path / "ref")
    assert run(tmp_path / "cut", stop_after=2) is None  # the third iteration asked, never run
    again = _selection(
        tmp_path / "cut",
        tiny_models,
        "Pendulum-v1",
        dataset=pendulum_ds,
        storage=tmp_path / "cut" / "s.jsonl",
    )
    assert len(again.replayed) == 2 and again.spent == 150  # the untold ask stays spent
    # The budget left (50) buys one more iteration: ft_3, made where ft_2 left off.
    res = again.optimize()
    assert (res.name, res.checkpoint, res.spent) == ("a", 3, 200)
    assert again.system.env_steps == 50
    assert ref.result().checkpoint == 4
    # ft_3 after the resume is the uninterrupted run's ft_3: same seed, weights and buffer.
    for j in (1, 2, 3):
        train = [
            json.loads((tmp_path / d / "c" / "a" / f"ft_{j}.json").read_text())["train"]
            for d in ("ref", "cut")
        ]
        assert train[0] == train[1], j

"""Candidate specs, pool files, algorithm building and pretraining (real d3rlpy, tiny)."""

from __future__ import annotations

import pytest

pytest.importorskip("d3rlpy")

import dataclasses
import json
import os

import d3rlpy
import numpy as np
from d3rlpy.models import VectorEncoderFactory
from d3rlpy.preprocessing import MinMaxActionScaler

from o2o_select.core.errors import O2OError
from o2o_select.rl.envs import make_env
from o2o_select.rl.pool import (
    CandidateSpec,
    build_algo,
    default_grid,
    env_action_bounds,
    load_pool_file,
    pretrain,
    resolve_algo,
    spec_config,
    validate_spec,
)

DEFAULT_CFG = {
    "AWAC": d3rlpy.algos.AWACConfig,
    "IQL": d3rlpy.algos.IQLConfig,
    "CalQL": d3rlpy.algos.CalQLConfig,
    "ReBRAC": d3rlpy.algos.ReBRACConfig,
}


def _fields(cfg):
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def test_default_grid_is_the_papers_16():
    grid = default_grid()
    assert len(grid) == 16
    assert len({s.name for s in grid}) == 16
    assert len({json.dumps(s.to_dict(), sort_keys=True) for s in grid}) == 16
    assert "IQL-bs256-lr3e-4" in {s.name for s in grid}
    assert "IQL-bs128-lrhalf" in {s.name for s in grid}
    for algo, cls in DEFAULT_CFG.items():
        d = _fields(cls())
        lr_keys = [k for k in d if k.endswith("learning_rate")]
        assert len(lr_keys) >= 2
        mine = [s for s in grid if s.algo == algo]
        assert len(mine) == 4
        seen = set()
        for s in mine:
            got = _fields(spec_config(s))
            bs_half = got["batch_size"] == d["batch_size"] // 2
            assert bs_half or got["batch_size"] == d["batch_size"]
            halves = {got[k] == pytest.approx(d[k] / 2) for k in lr_keys}
            assert len(halves) == 1  # every rate halved, or none
            lr_half = halves.pop()
            if not lr_half:
                assert all(got[k] == d[k] for k in lr_keys)
            seen.add((bs_half, lr_half))
            # everything else stays d3rlpy's default
            for k, v in d.items():
                if k != "batch_size" and k not in lr_keys:
                    assert repr(got[k]) == repr(v), (s.name, k)
            assert ("lrhalf" in s.name) == lr_half
            assert f"bs{got['batch_size']}" in s.name
        assert seen == {(False, False), (False, True), (True, False), (True, True)}


def test_resolve_algo_case_insensitive():
    assert resolve_algo("iql")[0] == "IQL"
    assert resolve_algo("CALQL")[0] == "CalQL"
    assert resolve_algo("td3+bc")[0] == "TD3PlusBC"
    assert resolve_algo("ReBRACConfig")[1] is d3rlpy.algos.ReBRACConfig
    with pytest.raises(O2OError, match="unknown algorithm 'dqn'"):
        resolve_algo("dqn")  # discrete-only


def _check_tiny_iql(cfg):
    for k in ("actor_encoder_factory", "critic_encoder_factory", "value_encoder_factory"):
        enc = getattr(cfg, k)
        assert isinstance(enc, VectorEncoderFactory) and list(enc.hidden_units) == [32, 32]


def test_pool_file_json(tmp_path):
    p = tmp_path / "pool.json"
    p.write_text(
        json.dumps(
            {
                "candidates": [
                    {
                        "name": "small-iql",
                        "algo": "iql",
                        "hidden_units": [32, 32],
                        "overrides": {"batch_size": 64, "expectile": 0.8},
                    },
                    {
                        "name": "rb",
                        "algo": "rebrac",
                        "overrides": {
                            "critic_encoder_factory": {
                                "type": "vector",
                                "params": {"hidden_units": [16], "use_layer_norm": True},
                            },
                            "observation_scaler": "standard",
                        },
                    },
                ],
                "grid": {
                    "algos": ["awac"],
                    "batch_size": ["default", "half", 100],
                    "learning_rate": ["half"],
                },
            }
        )
    )
    specs = load_pool_file(p)
    assert [s.name for s in specs][:2] == ["small-iql", "rb"]
    assert [s.name for s in specs[2:]] == [
        "AWAC-bs1024-lrhalf",
        "AWAC-bs512-lrhalf",
        "AWAC-bs100-lrhalf",
    ]
    cfg = spec_config(specs[0])
    _check_tiny_iql(cfg)
    assert cfg.batch_size == 64 and cfg.expectile == 0.8
    rb = spec_config(specs[1])
    assert (
        rb.critic_encoder_factory.hidden_units == [16] and rb.critic_encoder_factory.use_layer_norm
    )
    assert type(rb.observation_scaler).__name__ == "StandardObservationScaler"
    assert spec_config(specs[4]).actor_learning_rate == pytest.approx(1.5e-4)
    # specs are plain JSON and round-trip
    assert CandidateSpec.from_dict(json.loads(json.dumps(specs[1].to_dict()))) == specs[1]


def test_pool_file_toml(tmp_path):
    p = tmp_path / "pool.toml"
    p.write_text(
        '[[candidates]]\nname = "a"\nalgo = "IQL"\nhidden_units = [32, 32]\n'
        "[candidates.overrides]\nactor_learning_rate = 1e-3\n\n"
        '[[grid]]\nalgos = ["calql", "ReBRAC"]\n'
        'batch_size = ["half"]\nlearning_rate = ["default"]\n'
        "[grid.overrides]\nhidden_units = [32, 32]\n"
    )
    specs = load_pool_file(p)
    assert [s.name for s in specs] == ["a", "CalQL-bs128-lr1e-4", "ReBRAC-bs512-lr1e-3"]
    _check_tiny_iql(spec_config(specs[0]))
    assert spec_config(specs[0]).actor_learning_rate == 1e-3
    assert spec_config(specs[2]).actor_encoder_factory.hidden_units == [32, 32]


@pytest.mark.parametrize(
    "entry, needle",
    [
        ({"name": "c1", "algo": "NoSuchAlgo"}, "candidate 'c1': unknown algorithm 'NoSuchAlgo'"),
        (
            {"name": "c2", "algo": "iql", "overrides": {"expectyle": 0.5}},
            "candidate 'c2': field 'expectyle'",
        ),
        ({"name": "c3", "algo": "iql", "batch_size": "big"}, "candidate 'c3': field 'batch_size'"),
        (
            {
                "name": "c4",
                "algo": "iql",
                "actor_encoder_factory": {"type": "vector", "params": {"units": [3]}},
            },
            "candidate 'c4': field 'actor_encoder_factory': unknown parameter",
        ),
        (
            {"name": "c5", "algo": "iql", "critic_encoder_factory": "resnet"},
            "candidate 'c5': field 'critic_encoder_factory'",
        ),
        ({"name": "bad/name", "algo": "iql"}, "candidate name 'bad/name'"),
    ],
)
def test_pool_file_errors_name_file_candidate_field(tmp_path, entry, needle):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps([entry]))
    with pytest.raises(O2OError) as e:
        load_pool_file(p)
    assert str(p) in str(e.value) and needle in str(e.value)


def test_pool_file_shape_errors(tmp_path):
    for name, text, needle in [
        ("a.yaml", "[]", "must end in .json or .toml"),
        ("b.json", "{", "not valid JSON"),
        ("c.json", '{"cands": []}', "unknown top-level key"),
        (
            "d.json",
            '[{"name": "x", "algo": "iql"}, {"name": "x", "algo": "awac"}]',
            "appears twice",
        ),
        ("e.toml", "[[grid]]\nalgos = []\n", "'algos' must be a non-empty list"),
    ]:
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(O2OError, match=needle):
            load_pool_file(p)
    with pytest.raises(O2OError, match="cannot read"):
        load_pool_file(tmp_path / "missing.json")


def test_build_algo_scales_actions_only_when_needed(tiny_spec):
    pend = make_env("Pendulum-v1", 0)
    algo = build_algo(tiny_spec("p", "ReBRAC"), pend, seed=0)
    sc = algo.config.action_scaler
    assert isinstance(sc, MinMaxActionScaler)
    np.testing.assert_allclose(sc.minimum, [-2.0]) and np.testing.assert_allclose(sc.maximum, [2.0])
    a = algo.predict(np.zeros((4, 3), np.float32))
    assert a.shape == (4, 1) and np.all(np.abs(a) <= 2.0)
    ip = make_env("InvertedPendulumBulletEnv-v0", 0)
    assert build_algo(tiny_spec("q", "IQL"), ip, seed=0).config.action_scaler is None
    # shapes form, same seed -> same initial weights
    b1 = build_algo(
        tiny_spec("r", "AWAC"), ((3,), 1), seed=3, action_bounds=env_action_bounds(pend)
    )
    b2 = build_algo(
        tiny_spec("r", "AWAC"), ((3,), 1), seed=3, action_bounds=env_action_bounds(pend)
    )
    x = np.ones((2, 3), np.float32)
    np.testing.assert_array_equal(b1.predict(x), b2.predict(x))
    with pytest.raises(O2OError, match="needs data to fit"):
        build_algo(tiny_spec("s", "IQL", observation_scaler="standard"), ((3,), 1), seed=0)
    with pytest.raises(O2OError, match="field 'foo'"):
        validate_spec(CandidateSpec("t", "IQL", {"foo": 1}))


def test_pretrain_checkpoint_and_skip(tmp_path, pendulum_ds, tiny_spec):
    bounds = env_action_bounds(make_env("Pendulum-v1"))
    spec = tiny_spec("IQL-tiny", "IQL")
    r = pretrain(spec, pendulum_ds, 40, tmp_path, seed=0, action_bounds=bounds)
    assert not r.skipped
    ckpt = tmp_path / "IQL-tiny" / "pretrained.d3"
    meta = json.loads((tmp_path / "IQL-tiny" / "meta.json").read_text())
    assert r.path == str(ckpt) and meta["n_steps"] == 40 and meta["grad_step"] == 40
    assert (
        meta["seed"] == 0
        and meta["spec"] == spec.to_dict()
        and meta["d3rlpy"] == d3rlpy.__version__
    )
    assert not [f for f in os.listdir(ckpt.parent) if ".tmp" in f]
    algo = d3rlpy.load_learnable(str(ckpt), device="cpu:0")
    assert isinstance(algo.config.action_scaler, MinMaxActionScaler)
    s0 = np.stack([e.observations[0] for e in pendulum_ds.episodes])
    assert np.all(np.isfinite(algo.predict(s0)))
    mtimes = (ckpt.stat().st_mtime_ns, (ckpt.parent / "meta.json").stat().st_mtime_ns)
    r2 = pretrain(spec, pendulum_ds, 40, tmp_path, seed=0, action_bounds=bounds)
    assert r2.skipped and r2.meta["wall_s"] == meta["wall_s"]
    assert (ckpt.stat().st_mtime_ns, (ckpt.parent / "meta.json").stat().st_mtime_ns) == mtimes
    with pytest.raises(O2OError, match=r"beyond ±1; pass action_bounds"):
        pretrain(spec, pendulum_ds, 40, tmp_path / "nobounds", seed=0)
    with pytest.raises(O2OError, match="n_steps=40, asked 41"):
        pretrain(spec, pendulum_ds, 41, tmp_path, seed=0, action_bounds=bounds)
    # same seed elsewhere -> bit-identical weights (reproducible)
    pretrain(spec, pendulum_ds, 40, tmp_path / "again", seed=0, action_bounds=bounds)
    again = d3rlpy.load_learnable(str(tmp_path / "again" / "IQL-tiny" / "pretrained.d3"))
    np.testing.assert_array_equal(again.predict(s0), algo.predict(s0))


def test_pretrain_from_dump_path(tmp_path, ip_ds, tiny_spec):
    p = tmp_path / "ds.h5"
    with p.open("w+b") as f:
        ip_ds.dump(f)
    r = pretrain(tiny_spec("RB", "ReBRAC"), str(p), 20, tmp_path / "out", seed=1)
    assert not r.skipped and r.meta["grad_step"] == 20
    with pytest.raises(O2OError, match="does not exist"):
        pretrain(tiny_spec("RB", "ReBRAC"), tmp_path / "nope.h5", 20, tmp_path / "out", seed=1)
    with pytest.raises(O2OError, match="positive integer"):
        pretrain(tiny_spec("RB", "ReBRAC"), ip_ds, 0, tmp_path / "out", seed=1)

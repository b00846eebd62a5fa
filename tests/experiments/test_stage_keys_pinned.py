"""Stage keys of the committed configs, pinned: a config refactor must not rekey finished work.

The pins were computed at the commit before ``[pool]`` / ``[offline]`` shared
``PoolSettings`` and ``[bank]`` became one ``BankConfig`` for ``o2o bank build``
and ``o2o experiment`` (issue 24): run folders keyed by that code (a build in
progress, the kept pools of ``benchmarks/suite-small/kept``, the committed banks'
provenance) must stay valid.  A deliberate change of a stage's settings bumps
its key's tag (``"sweep/2"``...) and updates these pins with the reason.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from o2o_select.experiments import expconfig as ec

ROOT = Path(__file__).resolve().parents[2]

#: config -> (pair, {stage: key}), computed with the code before the refactor (fe1594d, and
#: 2506e8e for configs changed since).
PINNED = {
    # Suite v2 (snapshots every 1K steps since 8df6b07: new dataset keys, so new pool,
    # OPE, sweep and bank keys), computed with the code before the refactor (2506e8e).
    "small": (
        ("HopperBulletEnv-v0", "random", 0),
        {
            "dataset": "d6d5a14dc9f1f692a89ad218715f49d47dce9bc377cfb92bea5877f9144438ac",
            "pool": "a7f4ff031415f7bef625e9858739806f910250ad43fad7329b4c2411df965a3f",
            "ope": "7d6e900a13f9959948a2817598c85c4a03ea2c296fb40032f4b94cdadb2c887d",
            "sweep": "765a6e5db5fb19acf4cb24895d64e58b2abef6feecf9efd1d1fad32e5ec0861f",
            "bank": "a6d0ff876f9f3bc3c90bfe729ab5d8314c320a6eee8067520b5f7f0e5a359d8a",
        },
    ),
    # Suite v1: the config the committed suite-small banks and kept pools were built with.
    "small-v1": (
        ("HopperBulletEnv-v0", "random", 0),
        {
            "dataset": "a95cef9f535540d628164f49958a0c962f07481ad6656206a6865e8088731406",
            "pool": "448c6abc1371a4e10bf25f479e52cdcfe44b5e0fc8d47c89765993d33d16ce50",
            "ope": "3b7fa0e95a2346c86fd2f3763578705989e978cefb0ec42e6ffc4468cfdc437f",
            "sweep": "9eeaefc9a502bdf44451b1288415fc038e63365171bae34cfb95f96a629286d8",
            "bank": "e66d6ccb33fbd076afed3e95f97287489b168e79314d6fac572b36aca926cb66",
        },
    ),
    "tiny": (
        ("Pendulum-v1", "random", 0),
        {
            "dataset": "f41bee6577e807bb0379346021273e7db3882f16c90a3aa8352162757c955196",
            "pool": "62344781e553c60dfab7de08defc601f2bfa4173f75e5dad19af289feb9b51fd",
            "ope": "720a03fd863f6f3659b2f2d1fdbc839ea7c45966cae394a18fb32d19dab9c3e0",
            "sweep": "2aa2e55cf4ad582d6b9d3c830cbfe1e24e0d619c99d60d9c1ef4f2bc8489baa3",
            "bank": "85152a3bbdbc2d7a32b4fe7598984f34c4bf65ddfa1be876644b7ffc7f9659f0",
        },
    ),
    "paper": (
        ("HopperBulletEnv-v0", "random", 0),
        {
            "dataset": "491faacc9e4551013066075cf86275dd9b7adf2dbe64d8a01d0ef82aca543f94",
            "pool": "8b3edcee323dde5f2fce497af60d705114e7af6a9768d4b76dbd87ceee114fa3",
            "ope": "f45ded34e43e844951a9a3e612def009971f921742e59751ba8229b41e9368ea",
            "sweep": "ec1659de4fa27cc496b0981f9e1058fedd78a26c6dfe6034a8f44edf064e41d1",
            "bank": "654d8c4088fddd107c524185d31e00a2dedb4528f2386bd4934b40fd840301b0",
        },
    ),
}


def _keys(cfg, env: str, kind: str, seed: int) -> dict[str, str]:
    return {
        "dataset": ec.dataset_key(cfg, env, seed),
        "pool": ec.pool_key(cfg, env, kind, seed),
        "ope": ec.ope_stage_key(cfg, env, kind, seed),
        "sweep": ec.sweep_key(cfg, env, kind, seed),
        "bank": ec.bank_key(cfg, env, kind, seed),
    }


@pytest.mark.parametrize("name", sorted(PINNED))
def test_stage_keys_of_the_committed_configs_are_pinned(name: str) -> None:
    cfg = ec.load_config(ROOT / "configs" / f"{name}.toml")
    (env, kind, seed), pinned = PINNED[name]
    assert _keys(cfg, env, kind, seed) == pinned
    # A bank's provenance records cfg.to_dict(); read back, it keys the same stages.
    back = ec.config_from_record(json.loads(json.dumps(cfg.to_dict())))
    assert _keys(back, env, kind, seed) == pinned


def test_small_toml_records_the_flat_pool_and_bank_tables_it_always_did() -> None:
    """The provenance layout (``config.pool`` / ``config.bank``) of ``configs/small.toml``."""
    d = ec.load_config(ROOT / "configs" / "small.toml").to_dict()
    assert d["pool"] == {
        "algos": ["AWAC", "IQL", "CalQL", "ReBRAC"],
        "hidden_units": [64, 64],
        "batch_size": 64,
        "pretrain_steps": 5000,
        "ope_steps": 10000,
        "fqe_hidden": [64, 64],
        "ope_key": "fqe-bounded",
    }
    assert d["bank"] == {
        "iterations": 32,
        "eval_episodes": 8,
        "finetune_steps": 500,
        "eval_steps": 500,
        "explore_std": 0.1,
        "probe_states": 256,
    }


def test_committed_kept_pools_and_banks_still_match_small_v1_toml() -> None:
    """``kept.json``'s dataset / pool keys and every committed v1 bank's sweep key (its
    provenance, checked through its recorded config) are those of ``configs/small-v1.toml``."""
    cfg = ec.load_config(ROOT / "configs" / "small-v1.toml")
    kept = sorted((ROOT / "benchmarks" / "suite-small" / "kept").glob("*/kept.json"))
    banks = sorted((ROOT / "benchmarks" / "suite-small" / "banks").glob("*.json.gz"))
    assert kept and banks
    for f in kept:
        k = json.loads(f.read_text())
        assert k["dataset_key"] == ec.dataset_key(cfg, k["env"], k["seed"]), f
        assert k["pool_key"] == ec.pool_key(cfg, k["env"], k["kind"], k["seed"]), f
    for f in banks:
        with gzip.open(f, "rt") as fh:
            b = json.load(fh)
        e, kind, s = b["env"], b["dataset"], b["seed"]
        assert ec.curves_key(b, e, kind, s) == ec.sweep_key(cfg, e, kind, s), f

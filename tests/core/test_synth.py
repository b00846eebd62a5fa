"""Synthetic curve banks: reproducible, valid, with the shapes and difficulties promised."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from o2o_select.core.bank import bank_to_dict, load_bank, validate_bank, write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.synth import SHAPES, SYNTH_DATASETS, SYNTH_ENVS, synth_bank


def test_deterministic_for_a_seed() -> None:
    a = bank_to_dict(synth_bank("SynthAnt-v0", "random", seed=4, n_checkpoints=9))
    b = bank_to_dict(synth_bank("SynthAnt-v0", "random", seed=4, n_checkpoints=9))
    assert a == b
    for other in (
        synth_bank("SynthAnt-v0", "random", seed=5, n_checkpoints=9),
        synth_bank("SynthAnt-v0", "medium", seed=4, n_checkpoints=9),
        synth_bank("SynthHopper-v0", "random", seed=4, n_checkpoints=9),
    ):
        assert bank_to_dict(other)["candidates"] != a["candidates"]


def test_default_bank_is_valid_and_complete(tmp_path: Path, check_banks) -> None:
    b = synth_bank()
    assert (b.env, b.dataset, b.seed) == ("SynthHopper-v0", "medium", 0)
    assert (b.n_candidates, b.n_checkpoints) == (16, 33)
    assert (b.finetune_steps, b.eval_steps) == (10000, 10000)
    assert validate_bank(bank_to_dict(b), "synth", budget=320_000) == []
    assert {c.extra["shape"] for c in b.candidates} == set(SHAPES)
    names = [c.name for c in b.candidates]
    assert len(set(names)) == 16
    assert names[0] == "AWAC-bsdefault-lrdefault" and names[-1] == "ReBRAC-bshalf-lrhalf"
    assert {c.algo for c in b.candidates} == {"AWAC", "IQL", "CalQL", "ReBRAC"}
    assert all("shape" not in c.hparams for c in b.candidates)  # strategies must not see it
    ckpt = b.candidates[0].checkpoints
    assert len(ckpt[0].eval) == 100 and ckpt[0].train is None
    for p in ckpt[1:]:
        assert p.train is not None and p.train.lengths.sum() <= b.finetune_steps
    path = write_bank(b, tmp_path / "s.json.gz")
    check_banks([path], budget=320000)
    assert bank_to_dict(load_bank(path)) == bank_to_dict(b)


def test_episode_lengths() -> None:
    hop = synth_bank("SynthHopper-v0", "random", n_checkpoints=5)
    lengths = np.concatenate([p.eval.lengths for c in hop.candidates for p in c.checkpoints])
    assert lengths.min() >= 1 and lengths.max() == 1000
    assert (lengths < 1000).mean() > 0.05  # some episodes end early (falls)
    cheetah = synth_bank("SynthHalfCheetah-v0", "random", n_checkpoints=5)
    assert all((p.eval.lengths == 1000).all() for c in cheetah.candidates for p in c.checkpoints)


def test_small_and_odd_sizes() -> None:
    b = synth_bank(
        "Custom-v3",
        "weird",
        n_candidates=3,
        n_checkpoints=1,
        episodes_per_checkpoint=1,
        episode_length=5,
        train_episodes=False,
    )
    assert (b.n_candidates, b.n_checkpoints) == (3, 1)
    assert validate_bank(bank_to_dict(b), "x") == []
    big = synth_bank(n_candidates=20, n_checkpoints=2, episodes_per_checkpoint=2)
    assert len({c.name for c in big.candidates}) == 20
    for bad in ({"n_candidates": 0}, {"n_checkpoints": -1}, {"episode_length": 2.5}):
        with pytest.raises(O2OError, match=next(iter(bad))):
            synth_bank(**bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("env", SYNTH_ENVS)
def test_values_are_plausible(env: str) -> None:
    for ds in SYNTH_DATASETS:
        b = synth_bank(env, ds, n_checkpoints=17, episodes_per_checkpoint=30)
        assert b.random_value < b.behavior_value
        assert b.oracle_value(160_000) > b.random_value  # the normaliser is usable


def _gain_and_start(dataset: str) -> tuple[float, float]:
    """Mean over seeds/envs of the normalised pretrained value and of the fine-tuning gain."""
    starts, gains = [], []
    for env in SYNTH_ENVS:
        for seed in range(3):
            b = synth_bank(env, dataset, seed, n_checkpoints=17, episodes_per_checkpoint=20)
            v = (b.values() - b.random_value) / (b.oracle_value(160_000) - b.random_value)
            starts.append(v[:, 0].mean())
            gains.append((v[:, -1] - v[:, 0]).mean())
    return float(np.mean(starts)), float(np.mean(gains))


def test_datasets_differ_in_difficulty() -> None:
    s_rand, g_rand = _gain_and_start("random")
    s_exp, g_exp = _gain_and_start("medium-expert")
    assert s_exp > s_rand + 0.2  # expert data: strong pretrained policies
    assert g_rand > g_exp + 0.1  # weak data: fine-tuning helps much more
    assert g_rand > 0.2


def test_ope_is_correlated_but_imperfect() -> None:
    corrs, best_hits = [], 0
    for seed in range(6):
        b = synth_bank("SynthWalker2D-v0", "medium", seed, n_checkpoints=1)
        ope = np.array([c.ope for c in b.candidates])
        v0 = b.values()[:, 0]
        corrs.append(np.corrcoef(np.argsort(np.argsort(ope)), np.argsort(np.argsort(v0)))[0, 1])
        best_hits += int(np.argmax(ope) == np.argmax(v0))
    assert np.mean(corrs) > 0.4
    assert best_hits < 6  # OPE does not always pick the best pretrained policy


def test_shapes_behave_as_named() -> None:
    collapses, improves = [], []
    for seed in range(4):
        b = synth_bank("SynthHopper-v0", "medium", seed)
        v = (b.values() - b.random_value) / (2600.0 - b.random_value)
        for c, row in zip(b.candidates, v, strict=True):
            shape = c.extra["shape"]
            if shape == "improve":
                improves.append(row[-5:].mean() - row[0])
            elif shape == "collapse":
                collapses.append(row[-5:].mean() - row[:3].max())
    assert np.mean(improves) > 0.15
    assert np.mean(collapses) < -0.15

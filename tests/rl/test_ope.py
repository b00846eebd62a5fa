"""OPE (FQE + the candidate's critic) and the behavior value (real d3rlpy, tiny)."""

from __future__ import annotations

import pytest

pytest.importorskip("d3rlpy")

import json
import math

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.rl.envs import make_env
from o2o_select.rl.ope import behavior_value, estimate_candidate_ope, estimate_ope, load_ope
from o2o_select.rl.pool import env_action_bounds, pretrain


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory, pendulum_ds, tiny_spec):
    out = tmp_path_factory.mktemp("ope")
    bounds = env_action_bounds(make_env("Pendulum-v1"))
    r = pretrain(tiny_spec("IQL-t", "IQL"), pendulum_ds, 30, out, seed=0, action_bounds=bounds)
    return out, r.path


def test_behavior_value_is_mean_episode_return(pendulum_ds):
    rets = [float(np.sum(e.rewards)) for e in pendulum_ds.episodes]
    assert len(rets) == 6
    assert behavior_value(pendulum_ds) == pytest.approx(np.mean(rets))


def test_ope_finite_and_cached(pretrained, pendulum_ds):
    out, ckpt = pretrained
    kw = {"fqe_hidden": (32, 32), "batch_size": 32}
    r = estimate_ope(ckpt, pendulum_ds, 30, seed=0, **kw)
    assert math.isfinite(r["fqe"]) and math.isfinite(r["critic"])
    assert r["n_initial_states"] == len(pendulum_ds.episodes)
    f = out / "IQL-t" / "ope.json"
    assert json.loads(f.read_text())["fqe"] == r["fqe"]
    mtime = f.stat().st_mtime_ns
    r2 = estimate_ope(ckpt, pendulum_ds, 30, seed=0, **kw)
    assert r2 == r and f.stat().st_mtime_ns == mtime  # not recomputed
    assert load_ope(out, "IQL-t") == r["fqe"] and load_ope(out, "IQL-t", "critic") == r["critic"]
    # other settings -> recomputed, and FQE is reproducible for a seed
    r3 = estimate_candidate_ope("IQL-t", out, pendulum_ds, 30, seed=1, **kw)
    assert r3["settings"]["seed"] == 1 and f.stat().st_mtime_ns != mtime
    r4 = estimate_ope(ckpt, pendulum_ds, 30, seed=1, cache=False, **kw)
    assert r4["fqe"] == r3["fqe"] and r4["critic"] == r["critic"]


def test_ope_with_algo_object_and_errors(pretrained, pendulum_ds, tmp_path):
    import d3rlpy

    _, ckpt = pretrained
    algo = d3rlpy.load_learnable(ckpt)
    r = estimate_ope(
        algo, pendulum_ds, 20, seed=0, fqe_hidden=(16,), batch_size=16, ope_path=tmp_path / "o.json"
    )
    assert math.isfinite(r["fqe"]) and (tmp_path / "o.json").is_file()
    s0 = np.stack([e.observations[0] for e in pendulum_ds.episodes])
    assert r["critic"] == pytest.approx(float(np.mean(algo.predict_value(s0, algo.predict(s0)))))
    with pytest.raises(O2OError, match="does not exist"):
        estimate_ope(tmp_path / "none.d3", pendulum_ds, 10, seed=0)
    with pytest.raises(O2OError, match="no OPE result"):
        load_ope(tmp_path, "nobody")


def test_ope_snapshots_ensemble_and_bounds(pretrained, pendulum_ds):
    from o2o_select.core.ope import bounded_score, value_bounds

    _, ckpt = pretrained
    kw = {"fqe_hidden": (16,), "batch_size": 16, "cache": False}
    one = estimate_ope(ckpt, pendulum_ds, 20, seed=3, snapshots=(5, 10), **kw)
    # A snapshot at step 10 of a 20-step run is the estimate of a 10-step run (same seed).
    ten = estimate_ope(ckpt, pendulum_ds, 10, seed=3, **kw)
    assert one["fqe_snapshots"]["10"] == pytest.approx(ten["fqe"], rel=1e-6)
    assert set(one["fqe_snapshots"]) == {"5", "10"}
    rew = np.concatenate([e.rewards.ravel() for e in pendulum_ds.episodes])
    lo, hi = value_bounds(float(rew.min()), float(rew.max()), 0.99)
    assert one["bounds"] == pytest.approx([lo, hi]) and hi == 0.0  # Pendulum rewards are <= 0
    assert one["fqe_bounded"] == bounded_score(one["fqe"], lo, hi)
    assert np.asarray(one["s0_values"]).shape == (1, len(pendulum_ds.episodes))
    ens = estimate_ope(ckpt, pendulum_ds, 10, seed=3, ensemble=3, **kw)
    assert len(ens["fqe_members"]) == 3 and ens["fqe_members"][0] == pytest.approx(ten["fqe"])
    assert ens["fqe"] == pytest.approx(np.mean(ens["s0_values"]), abs=1e-5)
    with pytest.raises(O2OError, match="snapshots"):
        estimate_ope(ckpt, pendulum_ds, 10, seed=0, snapshots=(10,), **kw)
    with pytest.raises(O2OError, match="ensemble"):
        estimate_ope(ckpt, pendulum_ds, 10, seed=0, ensemble=0, **kw)

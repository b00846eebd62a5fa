"""Kept datasets and pools: what a bank was made from, verified, and as good as the originals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("d3rlpy")

from o2o_select.core.errors import O2OError
from o2o_select.experiments.keep import keep_pair, load_kept
from o2o_select.rl.ope import estimate_ope
from o2o_select.rl.pool import CandidateSpec, load_policy, pretrain, quiet_d3rlpy

TINY = {"hidden_units": [16, 16], "batch_size": 16}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A random 3-d/1-d dataset as a d3rlpy buffer file and two tiny pretrained candidates."""
    quiet_d3rlpy()
    from d3rlpy.dataset import MDPDataset

    rng = np.random.default_rng(0)
    n = 200
    timeouts = np.zeros(n, np.float32)
    timeouts[49::50] = 1.0
    ds = MDPDataset(
        observations=rng.normal(size=(n, 3)).astype(np.float32),
        actions=rng.uniform(-1, 1, size=(n, 1)).astype(np.float32),
        rewards=rng.normal(size=n).astype(np.float32),
        terminals=np.zeros(n, np.float32),
        timeouts=timeouts,
    )
    root = tmp_path_factory.mktemp("keep")
    buf = root / "medium.d3buf"
    with open(buf, "w+b") as f:
        ds.dump(f)
    cands = []
    for name, algo in (("IQL-a", "IQL"), ("AWAC-b", "AWAC")):
        r = pretrain(CandidateSpec(name, algo, dict(TINY)), ds, 20, root / "pool", seed=0,
                     action_bounds=(np.array([-1.0]), np.array([1.0])))  # fmt: skip
        cands.append((name, Path(r.path)))
    return root, buf, cands


def _keep(made, dest: Path) -> Path:
    _, buf, cands = made
    return keep_pair(dest, "Pendulum-v1", "medium", 0, buf, cands, "d" * 64, "p" * 64)


def test_a_kept_pool_acts_and_estimates_as_the_original(made, tmp_path):
    root, buf, cands = made
    _keep(made, tmp_path / "k")
    kept = load_kept(tmp_path / "k")
    assert (kept.label, kept.pool_key) == ("Pendulum-v1-medium-s0", "p" * 64)
    assert [c.name for c in kept.candidates] == ["IQL-a", "AWAC-b"]
    s = np.random.default_rng(1).normal(size=(7, 3)).astype(np.float32)
    kw = {"fqe_hidden": (16,), "batch_size": 16, "cache": False}
    for (_, d3), c in zip(cands, kept.candidates, strict=True):
        a, b = load_policy(d3), load_policy(c.weights)
        np.testing.assert_array_equal(a.predict(s), b.predict(s))
        qa, qb = a.predict_value(s, a.predict(s)), b.predict_value(s, b.predict(s))
        np.testing.assert_array_equal(qa, qb)
        assert c.weights.stat().st_size < 0.6 * d3.stat().st_size  # no optimiser moments
        r0 = estimate_ope(d3, str(buf), 20, seed=3, **kw)
        r1 = estimate_ope(c.weights, str(kept.dataset), 20, seed=3, **kw)
        assert (r1["fqe"], r1["critic"]) == (r0["fqe"], r0["critic"])
    sums = (tmp_path / "k" / "SHA256SUMS").read_text().splitlines()
    assert len(sums) == 1 + 2 * 2 and all(len(x.split("  ")[0]) == 64 for x in sums)


def test_keeping_again_is_a_no_op_and_a_new_key_rewrites(made, tmp_path):
    man = _keep(made, tmp_path / "k")
    t = man.stat().st_mtime_ns
    assert _keep(made, tmp_path / "k").stat().st_mtime_ns == t
    _, buf, cands = made
    keep_pair(tmp_path / "k", "Pendulum-v1", "medium", 0, buf, cands, "d" * 64, "q" * 64)
    assert load_kept(tmp_path / "k").pool_key == "q" * 64


def test_a_tampered_or_incomplete_kept_folder_is_refused(made, tmp_path):
    _keep(made, tmp_path / "k")
    w = tmp_path / "k" / "candidates" / "IQL-a.pt"
    data = bytearray(w.read_bytes())
    data[-1] ^= 1
    w.write_bytes(bytes(data))
    with pytest.raises(O2OError, match=r"IQL-a\.pt: sha256 differs"):
        load_kept(tmp_path / "k")
    (tmp_path / "k" / "dataset.d3buf").unlink()
    with pytest.raises(O2OError, match="dataset.d3buf: listed in kept.json but missing"):
        load_kept(tmp_path / "k")
    man = tmp_path / "k" / "kept.json"
    doc = json.loads(man.read_text())
    doc["files"]["../../etc/passwd"] = "0" * 64
    man.write_text(json.dumps(doc))
    with pytest.raises(O2OError, match="missing"):
        load_kept(tmp_path / "k")
    man.write_text("[1")
    with pytest.raises(O2OError, match="kept.json: not a readable kept folder"):
        load_kept(tmp_path / "k")
    with pytest.raises(O2OError, match="not a readable kept folder"):
        load_kept(tmp_path / "nowhere")

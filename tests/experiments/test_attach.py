"""Attaching new off-policy estimates to a finished bank (no pool needed for the attach)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from o2o_select.core.bank import load_bank, write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.ope import bounded_score
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.attach import attach_estimates


def _result(fqe: float, critic: float) -> dict:
    """An ``estimate_ope`` result with two snapshots, as the OPE stage writes it."""
    return {
        "fqe": fqe,
        "critic": critic,
        "fqe_snapshots": {"10": fqe / 2},
        "bounds": [0.0, 250.0],
        "settings": {"n_steps": 30},
    }


def test_attach_replaces_ope_and_keeps_the_old_estimates(tmp_path: Path, check_banks) -> None:
    bank = synth_bank(n_candidates=3, n_checkpoints=5, episodes_per_checkpoint=4, seed=0)
    src = write_bank(bank, tmp_path / "b.json.gz")
    old = json.loads(gzip.decompress(src.read_bytes()))
    results = [_result(100.0, 5.0), _result(3e4, 6.0), _result(80.0, 7.0)]
    out = attach_estimates(
        src, results, "fqe-bounded", {"estimator": "fqe"}, tmp_path / "n.json.gz",
        stage_keys={"ope": "k" * 64},
    )  # fmt: skip
    d = json.loads(gzip.decompress(out.read_bytes()))
    for c, r, o in zip(d["candidates"], results, old["candidates"], strict=True):
        assert c["ope"] == bounded_score(r["fqe"], 0.0, 250.0)
        e = c["estimates"]
        assert e["fqe"] == r["fqe"] and e["fqe-10"] == r["fqe"] / 2 and e["fqe-30"] == r["fqe"]
        assert e["fqe-bounded-10"] == bounded_score(r["fqe"] / 2, 0.0, 250.0)
        if "fqe" in o:
            assert e["fqe-v1"] == o["fqe"]
    assert d["candidates"][1]["ope"] < d["candidates"][2]["ope"]  # out of range ranks last
    assert d["provenance"]["ope_attached"]["ope_key"] == "fqe-bounded"
    assert d["provenance"]["stage_keys"]["ope"] == "k" * 64
    assert set(d["estimates_meta"]) >= {"fqe", "fqe-bounded", "critic"}
    assert [c.ope for c in load_bank(out).candidates] == [c["ope"] for c in d["candidates"]]
    check_banks([out], budget=2 * 20000)


def test_attach_refuses_mismatched_results(tmp_path: Path) -> None:
    src = write_bank(
        synth_bank(n_candidates=3, n_checkpoints=3, episodes_per_checkpoint=4, seed=0),
        tmp_path / "b.json.gz",
    )
    with pytest.raises(O2OError, match="2 OPE results for 3 candidates"):
        attach_estimates(src, [_result(1, 1)] * 2, "fqe", {}, tmp_path / "x.json.gz")
    with pytest.raises(O2OError, match="ope_key 'nope'"):
        attach_estimates(src, [_result(1, 1)] * 3, "nope", {}, tmp_path / "x.json.gz")
    assert not (tmp_path / "x.json.gz").exists()

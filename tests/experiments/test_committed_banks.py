"""Every committed real curve bank passes the format's checks at both of the suite's budgets."""

from __future__ import annotations

from pathlib import Path

import pytest

from o2o_select.core.bank import load_bank, read_bank_json, validate_bank

ROOT = Path(__file__).resolve().parents[2]
V2 = sorted(ROOT.glob("benchmarks/suite-v2/banks/*.json.gz"))
BANKS = (
    sorted(ROOT.glob("benchmarks/suite-small/banks/*.json.gz"))
    + V2
    + sorted(ROOT.glob("benchmarks/results/pendulum-bank/*.json.gz"))
)


def test_there_are_committed_banks() -> None:
    assert len(BANKS) >= 9


@pytest.mark.parametrize("path", BANKS, ids=[p.name for p in BANKS])
def test_committed_bank_is_valid_at_both_budgets(path: Path) -> None:
    bank = load_bank(path)
    j = bank.n_checkpoints - 1
    obj = read_bank_json(path)
    for budget in ((j // 2) * bank.finetune_steps, j * bank.finetune_steps):
        assert validate_bank(obj, str(path), budget) == [], budget
    # What later strategies need, recorded while the candidates existed (suite banks).
    if "suite-small" in str(path) or "suite-v2" in str(path):
        assert "probe_states" in bank.extra
        assert all("probe_actions" in c.extra for c in bank.candidates)


@pytest.mark.parametrize("path", V2, ids=[p.name for p in V2])
def test_suite_v2_bank_ranks_by_the_default_ope_and_its_pool_is_kept(path: Path) -> None:
    """Suite v2: every estimate recorded, ``fqe-bounded`` as ``ope``, the pool kept and
    sha256-checked, and the kept pool is the one the bank's provenance names."""
    from o2o_select.experiments.keep import load_kept
    from o2o_select.experiments.ope_quality import ranking_estimate

    bank = load_bank(path)
    assert ranking_estimate(bank) == "fqe-bounded"
    for c in bank.candidates:
        est = c.extra["estimates"]
        assert {"fqe", "fqe-bounded", "critic"} <= set(est) and c.ope == est["fqe-bounded"]
    kept = load_kept(path.parents[1] / "kept" / path.name.removesuffix(".json.gz"))
    keys = bank.extra["provenance"]["stage_keys"]
    assert (kept.dataset_key, kept.pool_key) == (keys["dataset"], keys["pool"])
    assert [k.name for k in kept.candidates] == [c.name for c in bank.candidates]

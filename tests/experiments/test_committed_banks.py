"""Every committed real curve bank passes the format's checks at both of the suite's budgets."""

from __future__ import annotations

from pathlib import Path

import pytest

from o2o_select.core.bank import load_bank, read_bank_json, validate_bank

ROOT = Path(__file__).resolve().parents[2]
BANKS = sorted(ROOT.glob("benchmarks/suite-small/banks/*.json.gz")) + sorted(
    ROOT.glob("benchmarks/results/pendulum-bank/*.json.gz")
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
    if "suite-small" in str(path):
        assert "probe_states" in bank.extra
        assert all("probe_actions" in c.extra for c in bank.candidates)

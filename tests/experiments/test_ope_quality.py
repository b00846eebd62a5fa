"""How well each estimate a bank carries ranks: hand-computed Spearman ρ and the page section."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from o2o_select.core.bank.jsonio import bank_from_dict
from o2o_select.experiments.ope_quality import (
    bank_estimates,
    bank_quality,
    mean_interval,
    quality_lines,
    rank_correlation,
    ranking_estimate,
)


def _bank(v0: list[float], vj: list[float], cands: list[dict[str, Any]]) -> Any:
    doc = {
        "format": "o2o-curve-bank/1",
        "env": "E",
        "dataset": "medium",
        "seed": 0,
        "finetune_steps": 10,
        "eval_steps": 10,
        "behavior_value": 1.0,
        "random_value": 0.0,
        "candidates": [
            {
                "name": f"c{i}",
                "checkpoints": [
                    {"returns": [a], "lengths": [5]},
                    {"returns": [b], "lengths": [5]},
                ],
                **c,
            }
            for i, (a, b, c) in enumerate(zip(v0, vj, cands, strict=True))
        ],
    }
    return bank_from_dict(doc)


def test_spearman_by_hand() -> None:
    # ranks (1, 2, 3, 4) against (1, 3, 2, 4): d^2 = 0 + 1 + 1 + 0 = 2; 1 - 6*2/(4*15) = 0.8
    assert rank_correlation([1, 2, 3, 4], [10, 30, 20, 40]) == pytest.approx(0.8)
    assert rank_correlation([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert np.isnan(rank_correlation([1, 1, 1], [1, 2, 3]))  # a constant estimate ranks nothing


def test_bank_estimates_common_names_and_v1_fields() -> None:
    bank = _bank(
        [1, 2, 3],
        [3, 2, 1],
        [
            {"ope": 1, "estimates": {"a": 1.0, "b": 5.0}, "fqe": 9.0, "critic": 1.0},
            {"ope": 2, "estimates": {"a": 2.0}, "fqe": 8.0, "critic": 2.0},
            {"ope": 3, "estimates": {"a": 3.0, "b": 1.0}, "fqe": 7.0, "critic": 3.0},
        ],
    )
    est = bank_estimates(bank)
    assert sorted(est) == ["a", "critic", "fqe"]  # "b" is missing on one candidate
    assert est["fqe"] == [9.0, 8.0, 7.0]


def test_bank_quality_rhos_and_ranking_flag() -> None:
    bank = _bank(
        [1, 2, 3, 4],
        [4, 3, 2, 1],
        [{"ope": g, "estimates": {"good": g, "same": g, "bad": -g}} for g in (1, 2, 3, 4)],
    )
    q = {r.estimate: r for r in bank_quality(bank, "B")}
    assert q["good"].rho_v0 == pytest.approx(1.0) and q["good"].rho_final == pytest.approx(-1.0)
    assert q["bad"].rho_v0 == pytest.approx(-1.0)
    assert not any(r.ranks_bank for r in q.values())  # no provenance: unknown, not guessed
    bank.extra["provenance"] = {"config": {"pool": {"ope_key": "good"}}}
    q = {r.estimate: r for r in bank_quality(bank, "B")}
    assert q["good"].ranks_bank and not q["same"].ranks_bank and not q["bad"].ranks_bank
    bank.extra["provenance"]["ope_attached"] = {"ope_key": "bad"}  # o2o bank attach-ope
    assert ranking_estimate(bank) == "bad"
    bank.extra["provenance"] = {"config": {"pool": {}}}  # v1: built before ope_key existed
    assert ranking_estimate(bank) == "fqe"


def test_mean_interval_covers_mean_and_skips_nan() -> None:
    m, lo, hi = mean_interval([0.2, 0.4, float("nan"), 0.9, 0.5], seed=1)
    assert m == pytest.approx(0.5)
    assert 0.2 <= lo < m < hi <= 0.9
    assert mean_interval([0.3], seed=1)[0] == pytest.approx(0.3)
    assert np.isnan(mean_interval([0.3], seed=1)[1])
    assert mean_interval([0.1, 0.2, 0.3], seed=3) == mean_interval([0.1, 0.2, 0.3], seed=3)


def test_quality_lines_table() -> None:
    # An estimate's name cannot hold a "|" (the bank format refuses it); a bank label can.
    cands = [{"ope": o, "estimates": {"x.y": o}} for o in (1, 2, 3)]
    bank = _bank([1, 2, 3], [1, 3, 2], cands)
    bank.extra["provenance"] = {"config": {"pool": {"ope_key": "x.y"}}}
    rows = bank_quality(bank, "bank|1")
    text = "\n".join(quality_lines(rows))
    assert "| `x.y` | 1 | 1 | +1.00 | +0.50 |" in text  # ρ(v_J): ranks (1,3,2) -> 0.5
    assert "| bank\\|1 | +1.00 / 0.00* |" in text
    assert quality_lines([]) == []


def test_quality_lines_hold_out_the_banks_the_estimate_was_chosen_on() -> None:
    # Bank "sel": the estimate ranks v_0 exactly (+1); bank "a": reversed (-1); bank "b": v_0
    # ranks (1,2,3) against the estimate's (1,3,2): +0.5.  Held out of "sel": mean of -1, +0.5.
    rows = []
    for label, est in (("sel", [1, 2, 3]), ("a", [3, 2, 1]), ("b", [1, 3, 2])):
        cands = [{"ope": o, "estimates": {"e": o}} for o in est]
        rows += bank_quality(_bank([1, 2, 3], [1, 2, 3], cands), label)
    text = "\n".join(quality_lines(rows, chosen_on={"sel", "not-on-this-page"}))
    chosen = "chosen on `not-on-this-page`, `sel` (`[replay] ope_chosen_on`; 1 of these banks)"
    assert chosen in text
    row = next(ln for ln in text.splitlines() if ln.startswith("| `e` |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[0:3] == ["`e`", "3", "0"]
    assert cells[3].startswith("+0.17 [")  # (1 - 1 + 0.5) / 3
    # Regret@1 on v_0 (range 2): sel picks the best (0), a the worst (1), b the middle (0.5).
    assert cells[5].startswith("0.50 [")  # (0 + 1 + 0.5) / 3
    assert cells[6] == "2" and cells[7].startswith("-0.25 [")  # (-1 + 0.5) / 2
    assert cells[9].startswith("0.75 [")  # (1 + 0.5) / 2
    assert "| sel (chosen on) | +1.00 / 0.00 |" in text and "| a | -1.00 / 1.00 |" in text
    assert "held out" not in "\n".join(quality_lines(rows))


def test_regret_at_k_by_hand() -> None:
    from o2o_select.experiments.ope_quality import regret_at_k

    v = [10.0, 30.0, 20.0, 0.0]  # best 30, worst 0: range 30
    assert regret_at_k([4, 3, 2, 1], v) == pytest.approx(20 / 30)  # picks v=10
    assert regret_at_k([4, 3, 2, 1], v, k=2) == 0.0  # top 2 hold the best
    assert regret_at_k([0, 0, 0, 1], v) == 1.0  # picks the worst
    assert regret_at_k([1, 1, 0, 0], v) == pytest.approx(20 / 30)  # a tie goes to the first
    assert np.isnan(regret_at_k([1, 2], [5.0, 5.0]))


def test_ope_chosen_on_must_name_a_pair_of_the_suite() -> None:
    from pathlib import Path

    from o2o_select.core.errors import O2OError
    from o2o_select.experiments.expconfig import load_config

    cfg = load_config(Path(__file__).parents[2] / "configs" / "small.toml")
    # Suite v2's estimate was chosen on a v1 pool, which no pair of v2 was built from.
    assert cfg.replay.ope_chosen_on is None
    d = cfg.to_dict()
    from o2o_select.experiments.expconfig import config_from_record

    d["replay"]["ope_chosen_on"] = ["HopperBulletEnv-v0:medium:0"]
    assert config_from_record(d).replay.ope_chosen_on == ("HopperBulletEnv-v0:medium:0",)
    d["replay"]["ope_chosen_on"] = ["HopperBulletEnv-v0:medium:9"]

    with pytest.raises(O2OError, match=r"\[replay\] ope_chosen_on: 'HopperBulletEnv-v0:medium:9'"):
        config_from_record(d)

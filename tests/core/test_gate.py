"""The dataset-quality gate: OE where the dataset holds skill, FT where it does not."""

from __future__ import annotations

import dataclasses

import pytest

from o2o_select.core.bank import BankArena
from o2o_select.core.errors import ConfigError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import (
    FT,
    OE,
    DatasetGate,
    GateConfig,
    dataset_quality,
    make_strategy,
    run_strategy,
)
from o2o_select.core.synth import synth_bank


@pytest.mark.parametrize(
    ("v_b", "v_random", "expected"),
    [
        (20.1, 20.7, -0.6 / 20.7),  # Hopper random: behaviour = random
        (60.5, 20.7, 39.8 / 60.5),  # Hopper medium
        (-10.3, -283.3, 273.0 / 283.3),  # HalfCheetah medium: both negative
        (0.2, 0.1, 0.1),  # returns near 0: the scale is 1, not 0.2
        (5.0, 5.0, 0.0),
    ],
)
def test_dataset_quality_against_hand_computed_values(v_b, v_random, expected):
    assert dataset_quality(v_b, v_random) == pytest.approx(expected)


def _bank(v_b: float, random_value: float):
    bank = synth_bank(
        n_candidates=4,
        n_checkpoints=9,
        finetune_steps=1000,
        eval_steps=1000,
        episodes_per_checkpoint=8,
        episode_length=100,
        seed=3,
    )
    return dataclasses.replace(bank, behavior_value=v_b, random_value=random_value)


def _run(strategy, bank, budget=6000):
    arena = BankArena(bank, BudgetLedger(budget), rng=5)
    return run_strategy(strategy, arena, seed=11)


@pytest.mark.parametrize(("v_b", "arm"), [(-99.0, FT), (50.0, OE)])
def test_the_gate_runs_exactly_the_chosen_arm(v_b, arm):
    bank = _bank(v_b, -100.0)  # quality 0.01 (below 0.1) or 1.5
    gate = DatasetGate()
    got, want = _run(gate, bank), _run(arm(), bank)
    assert gate.chosen == arm.name
    assert (got.candidate, got.checkpoint, got.spent) == (
        want.candidate,
        want.checkpoint,
        want.spent,
    )
    assert [h.to_dict() for h in got.history] == [h.to_dict() for h in want.history]
    assert got.strategy == "gate"


def test_unknown_random_value_runs_the_above_arm():
    gate = DatasetGate()
    bank = _bank(-99.0, -100.0)
    arena = BankArena(bank, BudgetLedger(6000), rng=5)
    arena.random_value = None  # a live run without a random policy's value
    run_strategy(gate, arena, seed=11)
    assert gate.chosen == "oe" and gate.describe()["quality"] is None


def test_threshold_and_arms_are_settings():
    bank = _bank(50.0, -100.0)  # quality 1.5
    gate = make_strategy("gate", config=GateConfig(threshold=2.0, below="ft", above="oe"))
    _run(gate, bank)
    assert gate.chosen == "ft"


@pytest.mark.parametrize("bad", ["gate", "recommended", "cover", "ours", "best", "nope"])
def test_an_arm_with_settings_or_an_oracle_is_refused(bad):
    with pytest.raises(ConfigError, match="below"):
        GateConfig(below=bad)


def test_minimum_budget_covers_either_arm():
    k, ft, ev = 16, 500, 500
    assert DatasetGate.minimum_budget(ft, ev, k) == max(
        FT.minimum_budget(ft, ev, k), OE.minimum_budget(ft, ev, k)
    )
    msg = DatasetGate.budget_shortfall(10, ft, ev, k)
    assert msg is not None and "it may run ft or oe" in msg

"""OPE sensitivity: rankings by estimates, by the true v_0 and by v_0 degraded to a target ρ."""

import numpy as np
import pytest

from o2o_select.core.bank import BankError, load_bank, write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.replay import ReplaySpec, rank_by, replay, replay_runs
from o2o_select.experiments.sensitivity import (
    RHO_TOLERANCE,
    Ranking,
    degrade,
    degrade_seed,
    level_fields,
    parse_ranking,
    sensitivity_lines,
    sensitivity_summary,
    spearman,
    true_v0,
)


@pytest.fixture(scope="module")
def bank_file(tmp_path_factory):
    bank = synth_bank(n_candidates=8, n_checkpoints=5, episodes_per_checkpoint=5, seed=3)
    for k, c in enumerate(bank.candidates):
        c.extra["estimates"] = {"fqe-30k": float(k), "critic": float(-k)}
    p = tmp_path_factory.mktemp("b") / "SynthHopper-v0-medium-s0.json.gz"
    write_bank(bank, p)
    return p


def test_parse_ranking_forms_and_refusals():
    assert parse_ranking("ope") == Ranking("field", "ope")
    assert parse_ranking("estimates.fqe-30k") == Ranking("estimate", "fqe-30k")
    assert parse_ranking("v0") == Ranking("v0")
    assert parse_ranking("v0@0.6") == Ranking("degraded", rho=0.6, draw=0)
    assert parse_ranking("v0@-0.2#3").text == "v0@-0.2#3"
    for bad, needle in [
        ("v0@1.5", "must be in [-1, 1]"),
        ("v0@x", "expected v0@RHO"),
        ("estimates.", "an estimate's name"),
        ("a b", "expected ope"),
    ]:
        with pytest.raises(O2OError, match=needle.replace("[", r"\[")) as e:
            parse_ranking(bad)
        assert str(e.value).startswith("--ope-field") and "\n" not in str(e.value)


def test_spearman_hand_computed():
    # ranks (1, 2, 3, 4) vs (2, 1, 4, 3): d^2 = 4, rho = 1 - 6 * 4 / (4 * 15) = 0.6
    assert spearman([1, 2, 3, 4], [20, 10, 40, 30]) == pytest.approx(0.6)


@pytest.mark.parametrize("rho", [0.8, 0.4, 0.0, -0.2])
def test_degrade_hits_the_target_and_is_seeded(rho):
    v = np.random.default_rng(1).normal(size=16)
    s, got = degrade(v, rho, degrade_seed("b.json", rho, 0))
    assert abs(got - rho) <= RHO_TOLERANCE and got == pytest.approx(spearman(s, v))
    again, _ = degrade(v, rho, degrade_seed("b.json", rho, 0))
    other, _ = degrade(v, rho, degrade_seed("b.json", rho, 1))
    np.testing.assert_array_equal(s, again)
    assert not np.array_equal(s, other)


def test_degrade_at_one_keeps_the_order():
    v = [3.0, 1.0, 2.0, 5.0]
    s, got = degrade(v, 1.0, np.random.default_rng(0))
    assert got == pytest.approx(1.0) and list(np.argsort(s)) == list(np.argsort(v))
    with pytest.raises(O2OError, match="at least 3"):
        degrade([1.0, 2.0], 0.5, np.random.default_rng(0))


def test_rank_by_estimates_v0_and_degraded(bank_file):
    bank = load_bank(bank_file)
    v0 = true_v0(bank)
    assert [c.ope for c in rank_by(bank, "v0").candidates] == v0
    assert [c.ope for c in rank_by(bank, "estimates.critic").candidates] == [-k for k in range(8)]
    deg = rank_by(bank, "v0@0.2#1").candidates
    assert abs(spearman([c.ope for c in deg], v0) - 0.2) <= RHO_TOLERANCE
    assert [c.ope for c in deg] == [c.ope for c in rank_by(bank, "v0@0.2#1").candidates]


def test_unknown_estimate_or_a_bank_without_estimates_is_one_line(bank_file, tmp_path):
    with pytest.raises(BankError, match="'estimates' has no 'dr'.*it has critic, fqe-30k"):
        replay(
            [str(bank_file)], ReplaySpec(budgets=(20_000,), seeds=(0,), ope_field="estimates.dr")
        )
    plain = tmp_path / "plain.json"
    write_bank(synth_bank(n_candidates=4, n_checkpoints=5, episodes_per_checkpoint=5), plain)
    with pytest.raises(BankError, match="no 'estimates' to rank by estimates.fqe") as e:
        replay([str(plain)], ReplaySpec(budgets=(20_000,), seeds=(0,), ope_field="estimates.fqe"))
    assert "\n" not in str(e.value)


def test_records_carry_the_ranking_and_its_rho(bank_file):
    spec = ReplaySpec(budgets=(20_000,), seeds=(0,), strategies=("ope",), ope_field="v0")
    (rec,) = replay([str(bank_file)], spec)
    bank = load_bank(bank_file)
    v0 = true_v0(bank)
    assert rec["ranking"] == "v0" and rec["ranking_rho"] == pytest.approx(1.0)
    assert rec["selected"]["candidate"] == bank.candidates[int(np.argmax(v0))].name


def test_summary_averages_draws_per_level(bank_file):
    fields = level_fields([1.0, 0.4], 2)
    assert fields == ["v0", "v0@0.4#0", "v0@0.4#1"]
    recs = []
    for f in ["ope", *fields]:
        spec = ReplaySpec(budgets=(20_000,), seeds=(0, 1), strategies=("ope", "oe"), ope_field=f)
        recs += replay_runs([str(bank_file)], spec)
    summ = sensitivity_summary(recs, (20_000,))
    by = {lv["ranking"]: lv for lv in summ["levels"]}
    assert set(by) == {"ope", "v0", "v0@0.4"} and by["v0@0.4"]["draws"] == 2
    per_draw = [
        np.mean([r.score for r in recs if r.ranking == f and r.strategy == "ope"])
        for f in ("v0@0.4#0", "v0@0.4#1")
    ]  # one bank: the overall mean of a draw is the mean over its seeds
    cell = by["v0@0.4"]["scores"]["20000"]["ope"]
    assert cell["mean"] == pytest.approx(np.mean(per_draw))
    assert cell["sd"] == pytest.approx(np.std(per_draw))
    assert by["v0"]["rho"] == pytest.approx(1.0) and by["v0"]["target_rho"] == 1.0
    text = "\n".join(sensitivity_lines(summ, (20_000,), ["ope", "oe"]))
    assert "## OPE sensitivity" in text and "| v0@0.4 |" in text


def test_results_page_section_from_replay_config(tmp_path):
    """``[replay] sensitivity`` adds the section, its figure and its kept replays to a page."""
    import dataclasses
    from pathlib import Path

    from o2o_select.experiments.expconfig import ReplayConfig, load_config
    from o2o_select.experiments.results_page import (
        SENSITIVITY_FIGURE,
        replay_records,
        sensitivity_section,
    )

    bank = synth_bank(
        n_candidates=8, n_checkpoints=5, episodes_per_checkpoint=5, seed=3,
        finetune_steps=50, eval_steps=50,
    )  # fmt: skip
    for k, c in enumerate(bank.candidates):
        c.extra["estimates"] = {"fqe-30k": float(k), "critic": float(-k)}
    bank_file = write_bank(bank, tmp_path / "SynthHopper-v0-medium-s0.json.gz")
    tiny = Path(__file__).parents[2] / "configs" / "tiny.toml"
    rc = ReplayConfig(budgets=(150,), seeds=2, strategies=("ope", "oe"), sensitivity=(1.0, 0.0))
    cfg = dataclasses.replace(load_config(tiny), replay=rc)
    assert (
        sensitivity_section(
            dataclasses.replace(cfg, replay=dataclasses.replace(rc, sensitivity=None)),
            tmp_path,
            [bank_file],
            [],
        )
        == []
    )
    main = replay_records(cfg, tmp_path, [bank_file])
    lines = sensitivity_section(cfg, tmp_path, [bank_file], main)
    text = "\n".join(lines)
    assert "## OPE sensitivity" in text and (tmp_path / SENSITIVITY_FIGURE).is_file()
    rows = [ln.split(" | ")[0] for ln in lines if ln.startswith("| ") and "ranking" not in ln]
    # v0 (1 draw), v0@0 (2 draws), the bank's ope and its two estimates
    assert sorted(r.lstrip("| ") for r in rows) == sorted(
        ["v0", "v0@0", "ope", "estimates.critic", "estimates.fqe-30k"]
    )
    assert "| v0@0 | " in text and " | 2 | " in text
    again = sensitivity_section(cfg, tmp_path, [bank_file], main)  # kept replays reused
    assert again == lines


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"sensitivity": (1.5,)}, "[replay] sensitivity: rank correlations must be in [-1, 1]"),
        ({"sensitivity": (0.5,), "sensitivity_draws": 0}, "[replay] sensitivity_draws must be"),
    ],
)
def test_replay_config_refuses_bad_sensitivity(kw, needle):
    from o2o_select.experiments.expconfig import ReplayConfig

    with pytest.raises(O2OError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        ReplayConfig(**kw)


def test_recorded_configs_with_and_without_sensitivity_read_back():
    """A bank's provenance records the config; its [replay] sensitivity must read back
    (set, unset, and the empty list that records of 2506e8e wrote for unset)."""
    import json
    from pathlib import Path

    from o2o_select.experiments.expconfig import config_from_record, load_config

    cfg = load_config(Path(__file__).parents[2] / "configs" / "small.toml")
    assert cfg.replay.sensitivity == (1.0, 0.6, 0.2, -0.2)
    rec = json.loads(json.dumps(cfg.to_dict()))
    assert config_from_record(rec).to_dict() == rec
    old = dict(rec, replay=dict(rec["replay"], sensitivity=[]))
    assert config_from_record(old).replay.sensitivity is None

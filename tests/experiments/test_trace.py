import pytest

from o2o_select.cli import main
from o2o_select.core.bank import write_bank
from o2o_select.core.bank.model import BankCandidate, BankCheckpoint, CurveBank, Episodes
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.records import ReplayRecord, Selection
from o2o_select.experiments.trace import format_pool, format_trace


def _ckpt(*returns):
    return BankCheckpoint(eval=Episodes(returns=list(returns), lengths=[10] * len(returns)))


@pytest.fixture()
def bank():
    cands = [
        BankCandidate("a", "IQL", {}, ope=1.0, checkpoints=[_ckpt(0.0), _ckpt(2.0, 4.0)]),
        BankCandidate("b", "AWAC", {}, ope=5.0, checkpoints=[_ckpt(-1.0), _ckpt(7.0)]),
    ]
    return CurveBank(
        "E", "medium", 0, 10, 10, behavior_value=1.5, random_value=-2.0, candidates=cands
    )


def _record(history):
    return ReplayRecord(
        bank="E.json",
        env="E",
        dataset="medium",
        strategy="ours",
        seed=3,
        budget=20,
        score=55.0,
        value=3.0,
        selected=Selection("a", 1),
        ranking="ope",
        ranking_rho=-1.0,
        history=tuple(history),
    )


def test_pool_is_in_ranking_order_with_first_and_last_true_values(bank):
    rows = format_pool(bank).splitlines()[2:]
    assert rows == ["| 1 | b | 5.0 | -1.0 | 7.0 |", "| 2 | a | 1.0 | 0.0 | 3.0 |"]


def test_trace_rows_carry_observation_truth_forecast_and_spend(bank):
    hist = [
        {
            "iteration": 1,
            "candidate": "b",
            "checkpoint": 1,
            "estimate": 6.5,
            "n_episodes": 2,
            "sd": 0.5,
            "max_ucb": 9.25,
            "fallback": "too few points",
            "model": "last",
            "spent": 10,
        },
        {
            "iteration": 2,
            "candidate": "a",
            "checkpoint": 1,
            "estimate": None,
            "n_episodes": 0,
            "sd": None,
            "max_ucb": None,
            "fallback": None,
            "model": None,
            "spent": 20,
        },
    ]
    text = format_trace(bank, _record(hist))
    lines = text.splitlines()
    assert lines[0].startswith("### E.json · ours · N=20 · seed 3: picked a @1 (true v 3.0")
    assert "v_B 1.5 · random -2.0" in lines[2] and "rho with v_0 -1.00" in lines[2]
    assert lines[-2] == "| 1 | b | 1 | 6.5 ± 0.5 (2) | 7.0 | 9.2 | last (too few points) | 10 |"
    assert lines[-1] == "| 2 | a | 1 | - | 3.0 | - | - | 20 |"


def test_a_run_without_online_steps_says_so(bank):
    assert format_trace(bank, _record([])).endswith("\n\n(no online steps)")


def test_trace_refuses_a_record_without_history_or_a_foreign_candidate(bank):
    with pytest.raises(ValueError, match="no history"):
        format_trace(
            bank,
            ReplayRecord(
                bank="E", env="E", dataset="m", strategy="oe", seed=0, budget=1, score=0.0
            ),
        )
    bad = [{"candidate": "zz", "checkpoint": 0, "spent": 1}]
    with pytest.raises(ValueError, match="'zz'"):
        format_trace(bank, _record(bad))


def test_replay_trace_prints_every_run_and_the_ranked_pool(tmp_path, capsys):
    p = tmp_path / "SynthAnt-v0-medium-s0.json.gz"
    write_bank(
        synth_bank(env="SynthAnt-v0", n_candidates=3, n_checkpoints=5, episodes_per_checkpoint=4), p
    )
    rc = main(
        [
            "replay",
            str(p),
            "-b",
            "40000",
            "-s",
            "2",
            "--strategies",
            "ours",
            "oe",
            "--trace",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert out.count("the pool ranked by ope") == 1
    assert out.count("### SynthAnt-v0-medium-s0.json.gz · ") == 4  # 2 strategies x 2 seeds
    assert "· oe · N=40000 · seed 1" in out


def test_names_from_a_bank_file_cannot_break_the_table_or_the_terminal(bank):
    bank.candidates[0].name = "a|\x1b[31m"
    hist = [{"candidate": "a|\x1b[31m", "checkpoint": 1, "spent": 5}]
    row = format_trace(bank, _record(hist)).splitlines()[-1]
    assert "\x1b" not in row and "a\\|\\x1b[31m" in row
    assert row.count(" | ") == 7  # eight cells, none split by the name's pipe

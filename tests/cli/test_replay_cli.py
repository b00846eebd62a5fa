import json

import pytest

from o2o_select.cli import main
from o2o_select.cli.replay import expand_multi_options
from o2o_select.core.bank import write_bank
from o2o_select.core.synth import synth_bank


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    p = tmp_path_factory.mktemp("b") / "SynthAnt-v0-medium-s0.json.gz"
    write_bank(
        synth_bank(env="SynthAnt-v0", n_candidates=4, n_checkpoints=9, episodes_per_checkpoint=10),
        p,
    )
    return p


def test_expand_multi_options():
    assert expand_multi_options(["replay", "a.json", "--budget", "1", "2", "b.json"]) == [
        "replay",
        "a.json",
        "--budget",
        "1",
        "--budget",
        "2",
        "b.json",
    ]
    assert expand_multi_options(["--strategies", "ours", "oe,ft", "x.json", "--json", "f"]) == [
        "--strategies",
        "ours",
        "--strategies",
        "oe,ft",
        "x.json",
        "--json",
        "f",
    ]


def test_short_budget_option_takes_several_values_too():
    argv = ["replay", "a.json", "-b", "8000", "16000", "b.json"]
    assert expand_multi_options(argv) == ["replay", "a.json", "-b", "8000", "-b", "16000", "b.json"]


def test_two_budgets_two_tables_and_json(bank, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(
        [
            "replay",
            str(bank),
            "--budget",
            "40000",
            "80000",
            "--seeds",
            "2",
            "--json",
            str(out),
            "--plot",
            str(tmp_path / "fig"),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert text.count("| Environment | Dataset | OPE | Best | OE | FT | Ours |") == 2
    recs = json.loads(out.read_text())
    assert len(recs) == 2 * 5 * 2 and all(r["spent"] <= r["budget"] for r in recs)
    assert recs[0]["bank"] == bank.name
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == [
        "SynthAnt-v0-medium-s0-N40000-ours.png",
        "SynthAnt-v0-medium-s0-N80000-ours.png",
    ]


def test_latex_and_strategy_subset(bank, capsys):
    assert (
        main(
            [
                "replay",
                str(bank),
                "--budget",
                "40000",
                "--seeds",
                "1",
                "--strategies",
                "ours",
                "oe",
                "--format",
                "latex",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert r"\begin{tabular}" in out and "Ours" in out and "FT" not in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--budget", "40000", "--strategies", "ucb"], "unknown strategy 'ucb'"),
        (["--budget", "10000"], "smaller than one iteration"),
        (["--budget", "900000"], "needs 91 checkpoints, the bank has 9"),
        (["--budget", "40000", "--model", "ar2-foo"], "unknown forecast model"),
        (["--budget", "40000", "--format", "html"], "--format"),
        (["--budget", "40000", "--ope-field", "v0@2"], "must be in [-1, 1]"),
        (["--budget", "40000", "--ope-field", "v0@x"], "expected v0@RHO or v0@RHO#DRAW"),
        (["--budget", "40000", "--ope-field", "estimates.fqe"], "no 'estimates' to rank by"),
        (["--budget", "40000", "--unfittable", "zero"], "--unfittable must be one of last"),
    ],
)
def test_bad_input_is_one_line(bank, capsys, args, needle):
    rc = main(["replay", str(bank), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert needle in err[-1] and err[-1].startswith("error:")
    assert "Traceback" not in "\n".join(err)


def test_missing_bank(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.json"), "--budget", "40000"]) == 2
    assert "nope.json" in capsys.readouterr().err

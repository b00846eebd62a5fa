import json
import re
from pathlib import Path

import pytest

from o2o_select.cli import main
from o2o_select.cli.replay import expand_multi_options
from o2o_select.core.bank import write_bank
from o2o_select.core.synth import synth_bank

PENDULUM = (
    Path(__file__).parents[2] / "benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz"
)
FILES = {
    "report.md",
    "compare.json",
    "records.json",
    "score_vs_budget.png",
    "performance_profile.png",
}
CI = r"(-?\d+\.\d+) \[(-?\d+\.\d+), (-?\d+\.\d+)\]"


@pytest.fixture(scope="module")
def banks(tmp_path_factory):
    d = tmp_path_factory.mktemp("banks")
    out = []
    for ds in ("random", "medium-expert"):
        p = d / f"SynthAnt-v0-{ds}-s0.json.gz"
        write_bank(
            synth_bank(
                env="SynthAnt-v0",
                dataset=ds,
                n_candidates=4,
                n_checkpoints=9,
                episodes_per_checkpoint=10,
            ),
            p,
        )
        out.append(p)
    return out


@pytest.fixture(scope="module")
def synth_report(banks, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    rc = main(
        [
            "compare",
            *map(str, banks),
            "--budget",
            "40000",
            "80000",
            "--seeds",
            "2",
            "--reps",
            "300",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    return out


def _aggregate_rows(text: str) -> dict[tuple[str, str], list[float]]:
    """(budget, strategy) -> [mean, lo, hi, iqm, lo, hi, median, lo, hi] parsed from the page."""
    rows, budget = {}, None
    for line in text.splitlines():
        if m := re.match(r"## Budget ([\d,]+)", line):
            budget = m.group(1).replace(",", "")
        m = re.match(rf"\| (\S+) \| (\d+) \| {CI} \| {CI} \| {CI} \|$", line)
        if m and budget:
            rows[(budget, m.group(1))] = [float(x) for x in m.groups()[2:]]
    return rows


def test_multi_value_baselines():
    assert expand_multi_options(["compare", "a.json", "--baselines", "oe", "ft", "b.json"]) == [
        "compare",
        "a.json",
        "--baselines",
        "oe",
        "--baselines",
        "ft",
        "b.json",
    ]


def test_synthetic_report_files_and_numbers_parse(synth_report):
    assert {p.name for p in synth_report.iterdir()} == FILES
    text = (synth_report / "report.md").read_text()
    nums = json.loads((synth_report / "compare.json").read_text())
    assert nums["budgets"] == [40000, 80000] and nums["seeds"] == [0, 1]
    assert nums["strategies"] == ["ope", "best", "oe", "ft", "ours"]
    assert len(nums["banks"]) == 2 and nums["baselines"] == ["oe", "ft", "ours"]
    assert text.count("| Environment | Dataset | OPE | Best | OE | FT | Ours |") == 2
    rows = _aggregate_rows(text)
    assert len(rows) == 2 * 5
    for (b, s), v in rows.items():
        key = {"Best†": "best"}.get(s, s.lower())
        agg = nums["aggregates"][b][key]
        for k, name in enumerate(("mean", "iqm", "median")):
            point, lo, hi = v[3 * k : 3 * k + 3]
            assert lo <= point <= hi
            assert point == pytest.approx(agg[name]["point"], abs=0.051)
    assert "P(X > OE) | P(X > FT) | P(X > Ours)" in text
    poi = nums["probability_of_improvement"]["80000"]
    assert all(0 <= c["lo"] <= c["point"] <= c["hi"] <= 1 for d in poi.values() for c in d.values())
    # sweep: 2..4 iterations of 20K on banks of 9 checkpoints
    assert [p["budgets"] for p in nums["score_vs_budget"]["points"]] == [[40000], [60000], [80000]]
    assert "| 60,000 |" in text
    assert len(nums["performance_profile"]["taus"]) == 101
    made = re.search(r"Made by `(.+)`\.", text).group(1)
    assert made.startswith("o2o compare ") and "--budget 40000 80000 --seeds 2" in made
    recs = json.loads((synth_report / "records.json").read_text())
    assert len(recs) == 2 * 2 * 5 * 2 and "history" not in recs[0]


def test_from_json_reproduces_the_numbers(synth_report, banks, tmp_path):
    src = synth_report / "records.json"
    assert (
        main(
            [
                "compare",
                *map(str, banks),
                "--from-json",
                str(src),
                "--reps",
                "300",
                "--workers",
                "1",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    a = json.loads((synth_report / "compare.json").read_text())
    b = json.loads((tmp_path / "compare.json").read_text())
    for k in ("aggregates", "probability_of_improvement", "score_vs_budget", "performance_profile"):
        assert a[k] == b[k]
    # without banks the curve uses the records' budgets
    assert (
        main(
            [
                "compare",
                "--from-json",
                str(src),
                "--budget",
                "80000",
                "--strategies",
                "oe",
                "ours",
                "--reps",
                "100",
                "--out",
                str(tmp_path / "nobank"),
            ]
        )
        == 0
    )
    c = json.loads((tmp_path / "nobank" / "compare.json").read_text())
    assert c["budgets"] == [80000] and c["strategies"] == ["oe", "ours"]
    assert c["baselines"] == ["oe", "ours"]


def test_pendulum_bank(tmp_path, capsys):
    assert (
        main(
            [
                "compare",
                str(PENDULUM),
                "--budget",
                "8000",
                "16000",
                "--seeds",
                "2",
                "--reps",
                "300",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert Path(capsys.readouterr().out.strip()) == tmp_path / "report.md"
    assert {p.name for p in tmp_path.iterdir()} == FILES
    text = (tmp_path / "report.md").read_text()
    rows = _aggregate_rows(text)
    assert set(rows) == {
        (b, s) for b in ("8000", "16000") for s in ("OPE", "Best†", "OE", "FT", "Ours")
    }
    nums = json.loads((tmp_path / "compare.json").read_text())
    # 17 checkpoints of 1000 steps: k = 2..8 iterations of 2000 transitions
    assert [p["budgets"][0] for p in nums["score_vs_budget"]["points"]] == list(
        range(4000, 16001, 2000)
    )
    assert nums["aggregates"]["16000"]["ft"]["mean"]["point"] == pytest.approx(65.4, abs=0.05)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--budget", "40000", "--strategies", "ucb"], "unknown strategy 'ucb'"),
        (["--budget", "40000", "--baselines", "oe,ucb"], "unknown strategy 'ucb'"),
        (["--budget", "40000", "--strategies", "ours", "oe", "--baselines", "ft"], "baseline 'ft'"),
        (["--budget", "10000"], "smaller than one iteration"),
        (["--budget", "900000"], "needs 91 checkpoints, the bank has 9"),
        (["--budget", "40000", "--seeds", "0"], "--seeds"),
        (["--budget", "40000", "--reps", "0"], "--reps"),
        ([], "give at least one --budget"),
        (["--budget", "40000", "--sensitivity", "x"], "--sensitivity: expected comma-separated"),
        (["--budget", "40000", "--sensitivity", "2"], "must be in [-1, 1], got 2"),
        (["--budget", "40000", "--ope-field", "estimates.fqe"], "no 'estimates' to rank by"),
        (["--budget", "40000", "--ope-field", "v0@7"], "--ope-field 'v0@7'"),
        (["--budget", "40000", "--unfittable", "zero"], "--unfittable must be one of last"),
    ],
)
def test_bad_input_is_one_line(banks, tmp_path, capsys, args, needle):
    rc = main(["compare", str(banks[0]), *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert needle in err[-1] and err[-1].startswith("error:")
    assert "Traceback" not in "\n".join(err)
    assert not (tmp_path / "report.md").exists()


def test_missing_inputs(banks, tmp_path, capsys):
    assert main(["compare", str(tmp_path / "nope.json"), "--budget", "40000"]) == 2
    assert "nope.json: no such curve bank" in capsys.readouterr().err
    assert main(["compare", "--budget", "40000"]) == 2
    assert "give at least one curve bank" in capsys.readouterr().err
    assert main(["compare", "--from-json", str(tmp_path / "r.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "r.json").write_text("{")
    assert main(["compare", "--from-json", str(tmp_path / "r.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    (tmp_path / "r.json").write_text('[{"bank": "x"}]')
    assert main(["compare", "--from-json", str(tmp_path / "r.json")]) == 2
    assert "record 0 lacks" in capsys.readouterr().err


def test_sensitivity_section(banks, tmp_path):
    rc = main(
        ["compare", *map(str, banks), "--budget", "40000", "--seeds", "2", "--reps", "50",
         "--workers", "1", "--strategies", "ope", "oe", "ours", "--sensitivity", "1,0.4",
         "--sensitivity-draws", "2", "--out", str(tmp_path)]
    )  # fmt: skip
    assert rc == 0
    text = (tmp_path / "report.md").read_text()
    assert "## OPE sensitivity" in text and (tmp_path / "score_vs_rho.png").stat().st_size > 0
    assert "--sensitivity 1,0.4 --sensitivity-draws 2" in text
    levels = json.loads((tmp_path / "compare.json").read_text())["ope_sensitivity"]["levels"]
    by = {lv["ranking"]: lv for lv in levels}
    assert set(by) == {"ope", "v0", "v0@0.4"} and by["v0@0.4"]["draws"] == 2
    assert abs(by["v0@0.4"]["rho"] - 0.4) <= 0.02 and by["v0"]["rho"] == pytest.approx(1.0)
    # the ranking of the main tables is the sensitivity's `ope` row
    main_ope = json.loads((tmp_path / "compare.json").read_text())["aggregates"]["40000"]
    assert by["ope"]["scores"]["40000"]["oe"]["mean"] == pytest.approx(
        main_ope["oe"]["mean"]["point"]
    )


def test_the_reproduce_line_gives_the_forecast_options_that_differ_from_the_defaults():
    from o2o_select.cli.compare import _forecast_argv
    from o2o_select.core.forecast_settings import ForecastSettings

    assert _forecast_argv(ForecastSettings().ours_config(), "ope") == []
    s = ForecastSettings(model="ar1-const", quantile=90.0, pseudo_observations=2, standardize=False)
    assert _forecast_argv(s.ours_config(), "fqe") == [
        "--model",
        "ar1-const",
        "--quantile",
        "90.0",
        "--pseudo-obs",
        "2",
        "--raw-series",
        "--ope-field",
        "fqe",
    ]

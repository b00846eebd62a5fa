from pathlib import Path

import numpy as np
import pytest

from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.tables import format_table, mean_sd, table_rows


def rec(env, ds, strat, seed, score, budget=100):
    return ReplayRecord(
        bank=f"{env}-{ds}", env=env, dataset=ds, strategy=strat, seed=seed, budget=budget,
        score=score,
    )  # fmt: skip


RECS = [
    rec("hop", "medium", "ope", 0, 10),
    rec("hop", "medium", "ope", 1, 20),
    rec("hop", "medium", "best", 0, 90),
    rec("hop", "medium", "best", 1, 90),
    rec("hop", "medium", "ours", 0, 50),
    rec("hop", "medium", "ours", 1, 70),
    rec("hop", "random", "ope", 0, 30),
    rec("hop", "random", "ope", 1, 30),
    rec("hop", "random", "best", 0, 40),
    rec("hop", "random", "best", 1, 40),
    rec("hop", "random", "ours", 0, 0),
    rec("hop", "random", "ours", 1, 20),
    rec("ant", "medium", "ope", 0, 5),
    rec("ant", "medium", "best", 0, 5),
    rec("ant", "medium", "ours", 0, 5),
    rec("hop", "medium", "ours", 0, 99, budget=200),
]


def test_mean_sd_population():
    assert mean_sd([10, 20]) == (15.0, 5.0)


def test_rows_order_and_averages():
    strategies, rows = table_rows(RECS, 100)
    assert strategies == ["ope", "best", "ours"]
    kinds = [(r["env"], r["dataset"], r["kind"]) for r in rows]
    assert kinds == [
        ("ant", "medium", "cell"),
        ("ant", None, "env-average"),
        ("hop", "random", "cell"),
        ("hop", "medium", "cell"),
        ("hop", None, "env-average"),
        (None, None, "overall"),
    ]
    hop_avg = rows[4]["cells"]
    # mean of row means and of row s.d.s (the paper's convention)
    assert hop_avg["ope"] == pytest.approx(((30 + 15) / 2, (0 + 5) / 2))
    assert hop_avg["ours"] == pytest.approx(((10 + 60) / 2, (10 + 10) / 2))
    overall = rows[5]["cells"]["ours"]
    assert overall == pytest.approx(((5 + 10 + 60) / 3, (0 + 10 + 10) / 3))


def test_markdown_bold_excludes_oracle_and_marks_ties():
    md = format_table(RECS, 100, "markdown")
    lines = md.splitlines()
    med = next(line for line in lines if "| hop | medium |" in line)
    assert "**60.0 ± 10.0**" in med and "**90.0" not in med  # best is a reference, never bold
    ant = next(line for line in lines if "| ant | medium |" in line)
    assert ant.count("**") == 4  # ope and ours tie at 5.0: both bold
    assert "budget 100" in lines[0]


def test_latex_layout():
    tex = format_table(RECS, 100, "latex")
    assert r"\multicolumn{2}{c|}{Offline}" in tex and r"\multicolumn{1}{c}{Online}" in tex
    assert r"\textit{Overall Average}" in tex and r"\textbf{60.0 $\pm$ 10.0}" in tex


def test_unknown_format():
    with pytest.raises(ValueError):
        format_table(RECS, 100, "html")


def _rec(env, ds, bank_seed, strategy, budget, score):
    return ReplayRecord(
        bank=f"{env}-{ds}-s{bank_seed}", env=env, dataset=ds, bank_seed=bank_seed,
        strategy=strategy, seed=0, budget=budget, score=score,
    )  # fmt: skip


def _hopper_medium_two_seeds() -> list[ReplayRecord]:
    """Hopper medium, two bank seeds, up to two replay seeds each."""
    return [
        _rec("HopperBulletEnv-v0", "medium", 0, "oe", 8000, 10.0),
        _rec("HopperBulletEnv-v0", "medium", 0, "oe", 8000, 20.0),
        _rec("HopperBulletEnv-v0", "medium", 0, "ft", 8000, 40.0),
        _rec("HopperBulletEnv-v0", "medium", 1, "oe", 8000, 60.0),
        _rec("HopperBulletEnv-v0", "medium", 1, "ft", 8000, 30.0),
        _rec("HopperBulletEnv-v0", "medium", 1, "ft", 8000, 34.0),
    ]


def test_seed_table_splits_pairs_with_two_seeds_by_hand():
    from o2o_select.experiments.results_page import seed_table

    recs = [
        *_hopper_medium_two_seeds(),
        # A pair with one seed is not in the table.
        _rec("HopperBulletEnv-v0", "random", 0, "oe", 8000, 1.0),
    ]
    md = seed_table(recs, (8000,)).splitlines()
    assert md[0] == "| pair | budget | seeds | OE | FT | winner per seed |"
    # OE: (10 + 20) / 2 = 15.0 and 60.0; FT: 40.0 and (30 + 34) / 2 = 32.0.
    assert md[2] == "| hopper medium | 8K | s0 / s1 | 15.0 / 60.0 | 40.0 / 32.0 | FT / OE |"
    assert len(md) == 3
    assert seed_table(recs[-1:], (8000,)) == ""


def test_banks_of_one_env_seed_from_two_sac_runs_are_named(tmp_path):
    import gzip
    import json

    from o2o_select.experiments.results_page import dataset_build_lines

    def bank(name, kind, expert):
        sac = None if expert is None else {"index": 1, "step": expert[0], "value": expert[1]}
        doc = {
            "env": "AntBulletEnv-v0",
            "seed": 0,
            "dataset": kind,
            "provenance": {"dataset": {"sac_medium": sac, "sac_expert": sac}},
        }
        p = tmp_path / name
        p.write_bytes(gzip.compress(json.dumps(doc).encode()))
        return p

    same = [bank("a.json.gz", "medium", (180000, 157.7)), bank("b.json.gz", "random", None)]
    same.append(bank("c.json.gz", "medium-expert", (180000, 157.7)))
    assert dataset_build_lines(same) == []
    mixed = [*same, bank("d.json.gz", "medium-replay", (50000, 133.4))]
    (line,) = dataset_build_lines(mixed)
    assert line.startswith("- **AntBulletEnv-v0 s0**: its banks come from 2 different")
    assert "medium, medium-expert: best snapshot 157.7 at step 180000" in line
    assert "medium-replay: best snapshot 133.4 at step 50000" in line


def test_seed_spread_by_hand():
    from o2o_select.experiments.results_page import seed_spread

    recs = [
        *_hopper_medium_two_seeds(),
        _rec("AntBulletEnv-v0", "medium", 0, "oe", 8000, 5.0),
        _rec("AntBulletEnv-v0", "medium", 0, "ft", 8000, 1.0),
        _rec("AntBulletEnv-v0", "medium", 1, "oe", 8000, 9.0),
        _rec("AntBulletEnv-v0", "medium", 1, "ft", 8000, 3.0),
        # One seed only: left out.
        _rec("HopperBulletEnv-v0", "random", 0, "oe", 8000, 1000.0),
    ]
    md = seed_spread(recs, (8000,)).splitlines()
    # OE: Hopper per-seed means 15 / 60 (range 45), Ant 5 / 9 (range 4): means 10.0 / 34.5,
    # range 24.5; replay-seed s.d. only where a bank has 2 replays: Hopper s0 (10, 20) 7.07.
    assert md[2] == "| 8K | OE | 10.0 / 34.5 | 24.5 | 7.1 |"
    # FT: Hopper 40 / 32 (range 8), Ant 1 / 3 (2): 20.5 / 17.5, range 5.0; s.d. of (30, 34).
    assert md[3] == "| 8K | FT | 20.5 / 17.5 | 5.0 | 2.8 |"
    # Winners: Hopper FT / OE (differ), Ant OE / OE (same).
    assert md[-1] == "The winner is the same for every seed in 1 of 2 (pair, budget) rows."
    assert seed_spread(recs[-1:], (8000,)) == ""


def test_the_bank_table_gives_each_datasets_position_and_flags_a_low_medium() -> None:
    from o2o_select.core.bank import load_bank
    from o2o_select.experiments.results_page import (
        _low_medium_lines,
        bank_stats,
        dataset_position,
        stats_table,
    )

    # By hand: v_B 60, random 20, oracle 120: (60 - 20) / (120 - 20) = 40 %.
    assert dataset_position(60.0, 20.0, 120.0) == pytest.approx(0.4)
    assert np.isnan(dataset_position(10.0, 20.0, 20.0))  # no checkpoint beats random
    root = Path(__file__).resolve().parents[2] / "benchmarks/suite-small/banks"
    bank = load_bank(root / "HalfCheetahBulletEnv-v0-medium-s1.json.gz")
    s = bank_stats(bank)
    v = bank.values()
    want = (bank.behavior_value - bank.random_value) / (v.max() - bank.random_value)
    assert s["dataset_position"] == pytest.approx(want)
    table = stats_table({"hc-s1": s})
    assert f"| {100 * want:.0f} % |" in table
    # |D| as the dataset stage recorded it (HalfCheetah s1's medium: 20000 transitions)
    assert s["transitions"] == 20000 and "| hc-s1 | 20,000 |" in table
    assert all(row.count("|") == 13 for row in table.splitlines())  # 12
    assert "| hc-s1 | – |" in stats_table({"hc-s1": dict(s, transitions=None)})
    flagged = _low_medium_lines({"hc-s1": dict(s, kind="medium")})
    assert want < 0.2 and flagged and "hc-s1" in flagged[0]
    assert _low_medium_lines({"hc-s1": dict(s, kind="random")}) == []


def test_overall_interval_table_by_hand():
    from o2o_select.experiments.results_page import (
        OVERALL_REPS,
        OVERALL_SEED,
        overall_interval_table,
    )
    from o2o_select.experiments.stats import nested_bootstrap_mean_ci

    recs = [
        *_hopper_medium_two_seeds(),
        _rec("AntBulletEnv-v0", "medium", 0, "oe", 8000, 8.5),
        _rec("AntBulletEnv-v0", "medium", 0, "ft", 8000, 1.0),
        _rec("AntBulletEnv-v0", "medium", 0, "ft", 16000, 99.0),  # another budget
    ]
    md = overall_interval_table(recs, 8000).splitlines()
    assert md[0] == "| strategy | overall [95 % CI] | − OE [95 % CI] | banks above OE |"

    def ci(groups):
        p, lo, hi = nested_bootstrap_mean_ci(groups, OVERALL_REPS, rng=OVERALL_SEED)
        return f"{p:.1f} [{lo:.1f}, {hi:.1f}]"

    # Bank means over replay seeds: Hopper s0 OE 15, FT 40; s1 OE 60, FT 32; Ant OE 8.5, FT 1.
    # OE: cells (15 + 60) / 2 = 37.5 and 8.5, overall 23.0, the table's Overall Average.
    assert md[2] == f"| OE | {ci([[15.0, 60.0], [8.5]])} | – | – |"
    assert md[2].startswith("| OE | 23.0 [")
    # FT: cells 36 and 1, overall 18.5; FT - OE per bank 25, -28, -7.5: cells -1.5 and
    # -7.5, overall -4.5; above OE on 1 of 3 banks.
    ft = f"| FT | {ci([[40.0, 32.0], [1.0]])} | {ci([[25.0, -28.0], [-7.5]])} | 1 of 3 |"
    assert md[3] == ft
    assert md[3].startswith("| FT | 18.5 [") and "| -4.5 [" in md[3]
    assert len(md) == 4
    # Without OE at a budget there is no table.
    assert overall_interval_table(recs, 16000) == ""

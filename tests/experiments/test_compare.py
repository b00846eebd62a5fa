import json

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from o2o_select.core.bank import load_bank, write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.compare import (
    compare_report,
    max_budget,
    replay_with_sweep,
    score_grid,
    score_vs_budget_figure,
    sweep_iterations,
)
from o2o_select.experiments.records import ReplayRecord, records_from_json
from o2o_select.experiments.replay import ReplaySpec
from o2o_select.experiments.stats import (
    iqm,
    percentile_interval,
    performance_profile,
    performance_profile_ci,
    probability_of_improvement,
    probability_of_improvement_ci,
    stratified_bootstrap_ci,
    stratified_resample,
)

# -- stats: hand-computed values ----------------------------------------------


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(range(1, 9)) == pytest.approx(np.mean([3, 4, 5, 6]))
    assert iqm([[1, 2, 3, 4], [5, 6, 7, 8]]) == pytest.approx(4.5)  # flattened over tasks
    assert iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)  # floor(5/4) = 1 cut from each end
    assert iqm([7.0]) == 7.0
    np.testing.assert_allclose(iqm([[1, 2, 3, 4], [10, 20, 30, 40]], axis=1), [2.5, 25.0])


def test_percentile_interval():
    assert percentile_interval(np.arange(101), alpha=0.1) == (5.0, 95.0)
    lo, hi = percentile_interval(np.tile(np.arange(101), (2, 1)).T, alpha=0.1)
    np.testing.assert_allclose(lo, [5, 5])
    np.testing.assert_allclose(hi, [95, 95])


def test_stratified_resample_stays_within_each_task():
    # rliable's layout: (num_runs, num_tasks), a task per column
    scores = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])
    boot = stratified_resample(scores, 500, rng=0)
    assert boot.shape == (500, 3, 2)
    assert set(np.unique(boot[:, :, 0])) <= {0.0, 1.0, 2.0}
    assert set(np.unique(boot[:, :, 1])) <= {10.0, 11.0, 12.0}
    # Each task keeps its weight: every replication has 3 draws of each task.
    assert (boot[:, :, 1] >= 10).all()
    assert len(np.unique(boot[:, :, 0])) == 3  # the runs of a task are what is drawn


def test_bootstrap_ci_contains_the_point_and_is_reproducible():
    scores = np.random.default_rng(1).normal(50, 10, size=(4, 10))
    for stat in (np.mean, iqm, np.median):
        point, lo, hi = stratified_bootstrap_ci(scores, stat, reps=1000, rng=7)
        assert lo < point < hi
        assert point == pytest.approx(float(stat(scores.ravel())))
        assert stratified_bootstrap_ci(scores, stat, reps=1000, rng=np.random.default_rng(7)) == (
            point,
            lo,
            hi,
        )


def test_bootstrap_vectorised_and_row_by_row_agree():
    scores = np.random.default_rng(2).normal(size=(3, 5))
    a = stratified_bootstrap_ci(scores, iqm, reps=300, rng=3)  # has ``axis``: vectorised
    b = stratified_bootstrap_ci(scores, lambda x: iqm(x), reps=300, rng=3)
    assert a == pytest.approx(b)


def test_bootstrap_ci_of_two_runs_by_hand():
    # Resampling {0, 1} twice: mean 0 (p 1/4), 1/2 (p 1/2), 1 (p 1/4).
    point, lo, hi = stratified_bootstrap_ci([[0.0], [1.0]], np.mean, reps=4000, rng=0)
    assert (point, lo, hi) == (0.5, 0.0, 1.0)
    # one run per task (a row of tasks): nothing to resample, a degenerate interval
    assert stratified_bootstrap_ci([[0.0, 1.0]], np.mean, reps=400, rng=0) == (0.5, 0.5, 0.5)
    # The 30th and 70th percentiles both fall in the middle atom.
    assert stratified_bootstrap_ci([[0.0], [1.0]], np.mean, reps=4000, alpha=0.6, rng=0) == (
        0.5,
        0.5,
        0.5,
    )


def test_identical_runs_give_a_degenerate_interval():
    scores = [[1.0, 5.0], [1.0, 5.0], [1.0, 5.0]]  # 3 runs of 2 tasks
    for stat in (np.mean, iqm, np.median):
        point, lo, hi = stratified_bootstrap_ci(scores, stat, reps=200, rng=0)
        assert lo == hi == point == 3.0
    prof, plo, phi = performance_profile_ci(scores, [0, 2, 5], reps=200, rng=0)
    np.testing.assert_array_equal(prof, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(plo, prof)
    np.testing.assert_array_equal(phi, prof)


def test_probability_of_improvement_with_ties_by_hand():
    # runs on rows, tasks on columns; pairs (1,2)=0, (1,0)=1, (2,2)=1/2, (2,0)=1
    assert probability_of_improvement([[1], [2]], [[2], [0]]) == 0.625
    # second task: a tie only -> 1/2; average over tasks
    assert probability_of_improvement([[1, 3], [2, 3]], [[2, 3], [0, 3]]) == pytest.approx(0.5625)
    assert probability_of_improvement([[1], [1]], [[1], [1]]) == 0.5
    assert probability_of_improvement([[2], [3], [4]], [[0], [1]]) == 1.0
    # different run counts per strategy
    assert probability_of_improvement([[1], [2], [3]], [[2]]) == pytest.approx((0 + 0.5 + 1) / 3)


def test_probability_of_improvement_is_mann_whitney_and_antisymmetric():
    rng = np.random.default_rng(4)
    x = rng.integers(0, 5, size=(6, 3)).astype(float)  # 6 runs of 3 tasks, many ties
    y = rng.integers(0, 5, size=(4, 3)).astype(float)
    want = np.mean([mannwhitneyu(x[:, t], y[:, t]).statistic / (6 * 4) for t in range(3)])
    assert probability_of_improvement(x, y) == pytest.approx(want)
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1.0)


def test_probability_of_improvement_ci():
    rng = np.random.default_rng(5)
    x, y = rng.normal(1, 1, size=(8, 2)), rng.normal(0, 1, size=(8, 2))
    point, lo, hi = probability_of_improvement_ci(x, y, reps=500, rng=0)
    assert point == probability_of_improvement(x, y)
    assert 0 <= lo < point < hi <= 1
    assert probability_of_improvement_ci([[1], [1]], [[0], [0]], reps=50, rng=0) == (1.0, 1.0, 1.0)


def test_performance_profile_by_hand():
    np.testing.assert_array_equal(performance_profile([10, 20, 30, 40], [0, 20, 40]), [1, 0.5, 0])
    np.testing.assert_array_equal(performance_profile([[10, 20], [30, 40]], [25]), [0.5])
    prof, lo, hi = performance_profile_ci(
        np.random.default_rng(6).uniform(0, 100, (6, 3)), np.linspace(0, 100, 11), reps=300, rng=0
    )
    assert (lo <= prof + 1e-12).all() and (prof <= hi + 1e-12).all()
    assert (np.diff(prof) <= 0).all()


@pytest.mark.parametrize(
    "call",
    [
        lambda: stratified_bootstrap_ci([1, 2, 3], np.mean, rng=0),
        lambda: stratified_bootstrap_ci([[1, 2]], np.mean, alpha=1.5, rng=0),
        lambda: stratified_bootstrap_ci([[1, np.nan]], np.mean, rng=0),
        lambda: probability_of_improvement([[1, 2]], [[1], [2]]),
        lambda: performance_profile([], [0]),
    ],
)
def test_bad_stats_input_is_an_o2o_error(call):
    with pytest.raises(O2OError):
        call()


# -- the report -----------------------------------------------------------------


def _records(scores: dict[str, list[list[float]]], budget: int = 1000) -> list[ReplayRecord]:
    """Hand-made records: scores[strategy][bank][seed]."""
    out = []
    for s, rows in scores.items():
        for t, row in enumerate(rows):
            for seed, v in enumerate(row):
                out.append(
                    ReplayRecord(
                        bank=f"b{t}.json",
                        env="E-v0",
                        dataset="medium",
                        strategy=s,
                        seed=seed,
                        budget=budget,
                        score=v,
                    )
                )
    return out


HAND = {
    "best": [[100, 100, 100], [100, 100, 100]],
    "oe": [[10, 20, 30], [40, 50, 60]],
    "ours": [[30, 30, 30], [60, 60, 60]],
}


def test_report_numbers_are_the_stats_of_the_records(tmp_path):
    recs = _records(HAND)
    report = compare_report(recs, tmp_path, baselines=("oe",), reps=300, seed=3, command="o2o x")
    text = report.read_text()
    nums = json.loads((tmp_path / "compare.json").read_text())
    agg = nums["aggregates"]["1000"]
    assert agg["oe"]["mean"]["point"] == pytest.approx(35.0)
    assert agg["oe"]["iqm"]["point"] == pytest.approx(iqm([10, 20, 30, 40, 50, 60]))
    assert agg["oe"]["median"]["point"] == pytest.approx(35.0)
    # identical runs within each bank: degenerate interval
    assert agg["ours"]["mean"] == {"point": 45.0, "lo": 45.0, "hi": 45.0}
    assert agg["best"]["oracle"] and not agg["ours"]["oracle"]
    # ours beats oe's 10, 20 and ties 30 in bank 0 (2.5 / 3); same in bank 1
    poi = nums["probability_of_improvement"]["1000"]
    assert poi["ours"]["oe"]["point"] == pytest.approx(2.5 / 3)
    assert "oe" not in poi["oe"]
    assert nums["oracle_strategies"] == ["best"]
    assert nums["performance_profile"]["1000"]["oe"]["point"][0] == 1.0  # all > 0
    assert nums["performance_profile"]["1000"]["oe"]["point"][35] == 0.5  # 40, 50, 60 > 35
    assert "Made by `o2o x`." in text and "| Best† | 6 | 100.0 [100.0, 100.0]" in text
    assert "| Ours | 0.83 [" in text and "P(X > OE)" in text
    # one budget: the curve is a single point, so no score-versus-budget figure
    assert {p.name for p in tmp_path.iterdir()} == {
        "report.md",
        "compare.json",
        "records.json",
        "performance_profile.png",
    }
    assert "No figure: the curve has a single point" in text
    assert "score_vs_budget.png" not in text
    # same seed, same numbers
    compare_report(recs, tmp_path / "again", baselines=("oe",), reps=300, seed=3, command="o2o x")
    assert (tmp_path / "again" / "compare.json").read_text() == (
        tmp_path / "compare.json"
    ).read_text()


def test_report_refuses_bad_records(tmp_path):
    recs = _records(HAND)
    with pytest.raises(O2OError, match="baseline 'ft'"):
        compare_report(recs, tmp_path, baselines=("ft",))
    with pytest.raises(O2OError, match="no records at budget 5"):
        compare_report(recs, tmp_path, budgets=(5,))
    with pytest.raises(O2OError, match="oe has no record for b1.json, seed 2"):
        compare_report(
            [r for r in recs if not (r.strategy == "oe" and r.seed == 2 and r.bank == "b1.json")],
            tmp_path,
            baselines=(),
        )
    with pytest.raises(O2OError, match="two records"):
        compare_report(recs + recs[:1], tmp_path, baselines=())
    with pytest.raises(O2OError, match="record 0 is a dict, not a ReplayRecord"):
        compare_report([recs[0].to_dict()], tmp_path)
    with pytest.raises(O2OError, match="recs.json: record 0 lacks score"):
        records_from_json(
            [{k: v for k, v in recs[0].to_dict().items() if k != "score"}], "recs.json"
        )
    with pytest.raises(O2OError, match="seed"):
        compare_report(recs, tmp_path, baselines=(), seed=-1)


def test_score_grid_is_rliables_runs_by_tasks():
    banks, seeds, grid = score_grid(_records(HAND), "budget", 1000)
    assert banks == ["b0.json", "b1.json"] and seeds == [0, 1, 2]
    # (num_runs, num_tasks): a row per replay seed, a column per bank
    assert grid["oe"].shape == (3, 2)
    np.testing.assert_array_equal(grid["oe"], np.array(HAND["oe"]).T)
    assert list(grid) == ["best", "oe", "ours"]  # the paper's order


def test_sweep_budgets(tmp_path):
    bank = synth_bank(n_candidates=3, n_checkpoints=9, episodes_per_checkpoint=5)
    # floor(N / 10000) + 1 <= 9  <=>  N <= 89999;  89999 // 20000 = 4
    assert max_budget(bank) == 89_999
    assert sweep_iterations(bank, ["ope", "oe", "ft", "ours"]) == [2, 3, 4]


def test_sweep_over_banks_with_different_steps_uses_iterations(tmp_path):
    paths = []
    for ft, ck in ((10_000, 9), (5_000, 13)):  # k <= 4 and k <= (13*5000-1)//15000 = 4
        p = tmp_path / f"SynthHopper-v0-medium-ft{ft}.json.gz"
        write_bank(
            synth_bank(
                n_candidates=3, n_checkpoints=ck, finetune_steps=ft, episodes_per_checkpoint=5
            ),
            p,
        )
        paths.append(p)
    banks = [load_bank(p) for p in paths]
    spec = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("ope", "oe"))
    recs, sweep = replay_with_sweep(banks, spec, workers=1)
    assert {r.budget for r in recs} == {40_000}
    assert sorted({(r.iterations, r.budget) for r in sweep}) == [
        (2, 30_000),
        (2, 40_000),
        (3, 45_000),
        (3, 60_000),
        (4, 60_000),
        (4, 80_000),
    ]
    compare_report(recs, tmp_path / "r", baselines=("oe",), sweep=sweep, reps=50)
    curve = json.loads((tmp_path / "r" / "compare.json").read_text())["score_vs_budget"]
    assert curve["x"] == "iterations" and [p["iterations"] for p in curve["points"]] == [2, 3, 4]


def _curve(xs, by="budget"):
    """Hand-made curve numbers: oe rises with x, best stays at 100."""
    return {
        "x": by,
        "points": [
            {
                "iterations": None if by == "budget" else x,
                "budgets": [x * 1000] if by == "budget" else [x * 20_000],
                "strategies": {
                    "best": {"point": 100.0, "lo": 100.0, "hi": 100.0},
                    "oe": {"point": 10.0 * k, "lo": 10.0 * k - 1, "hi": 10.0 * k + 1},
                },
            }
            for k, x in enumerate(xs)
        ],
    }


def _lines(fig):
    (ax,) = fig.axes
    return ax, {ln.get_label(): ln for ln in ax.get_lines()}


def test_score_vs_budget_figure_holds_a_line_per_strategy_over_the_budgets():
    fig = score_vs_budget_figure(_curve([8, 16, 24]), ["best", "oe"], "t")
    ax, lines = _lines(fig)
    assert set(lines) == {"Best† (oracle)", "OE"}
    for ln in lines.values():
        assert len(ln.get_xdata()) == 3  # a point per budget, joined
        assert ln.get_linestyle() in ("-", "--")
    np.testing.assert_array_equal(lines["OE"].get_xdata(), [8, 16, 24])  # K transitions
    np.testing.assert_array_equal(lines["OE"].get_ydata(), [0, 10, 20])
    lo, hi = ax.get_xlim()
    assert lo < 8 and hi > 24 and hi - lo < 1.2 * (24 - 8)  # spans the budgets, no more
    assert len(ax.collections) == 2  # a CI band per strategy
    assert "K transitions" in ax.get_xlabel()
    _, by_k = _lines(score_vs_budget_figure(_curve([2, 3], "iterations"), ["oe"], "t"))
    np.testing.assert_array_equal(by_k["OE"].get_xdata(), [2, 3])


def test_a_single_budget_makes_no_score_vs_budget_figure(tmp_path):
    from o2o_select.experiments.compare import plot_score_vs_budget

    assert score_vs_budget_figure(_curve([16]), ["oe"], "t") is None
    stale = tmp_path / "score_vs_budget.png"
    stale.write_bytes(b"old figure")
    assert plot_score_vs_budget(_curve([16]), ["oe"], stale, "t") is None
    assert not stale.exists()  # an earlier report's figure does not outlive its curve
    assert plot_score_vs_budget(_curve([8, 16]), ["oe"], stale, "t") == stale
    assert stale.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_report_draws_the_swept_curve(tmp_path):
    p = tmp_path / "SynthHopper-v0-medium-s0.json.gz"
    write_bank(synth_bank(n_candidates=3, n_checkpoints=9, episodes_per_checkpoint=5), p)
    spec = ReplaySpec(budgets=(40_000,), seeds=(0, 1), strategies=("ope", "oe"))
    recs, sweep = replay_with_sweep([load_bank(p)], spec, workers=1)
    out = tmp_path / "r"
    compare_report(recs, out, baselines=("oe",), sweep=sweep, reps=50)
    assert "![score versus budget](score_vs_budget.png)" in (out / "report.md").read_text()
    assert (out / "score_vs_budget.png").is_file()
    curve = json.loads((out / "compare.json").read_text())["score_vs_budget"]
    assert [p["budgets"] for p in curve["points"]] == [[40_000], [60_000], [80_000]]
    ax, lines = _lines(score_vs_budget_figure(curve, ["ope", "oe"], "t"))
    assert {len(ln.get_xdata()) for ln in lines.values()} == {3}
    lo, hi = ax.get_xlim()
    assert lo < 40 < 80 < hi

"""The compute figures read from stage markers (hand-made markers, hand-computed sums)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from o2o_select.experiments.measured import Spent, _h, marker_seconds, spent


def _marker(path: Path, info: dict[str, object]) -> Path:
    path.write_text(json.dumps({"format": "o2o-stage/1", "key": "k", "files": {}, "info": info}))
    return path


def test_marker_seconds_reads_timed_and_counts_untimed(tmp_path: Path) -> None:
    a = _marker(tmp_path / "a.json", {"cpu_s": 7200.0, "wall_s": 3600.0})
    b = _marker(tmp_path / "b.json", {"grad_steps": 100})  # written before timing existed
    c = tmp_path / "c.json"
    c.write_text("{truncated")
    assert marker_seconds(a) == Spent(7200.0, 3600.0, 1, 1)
    assert marker_seconds(b) == Spent(0.0, 0.0, 0, 1)
    assert marker_seconds(c) == Spent(0.0, 0.0, 0, 1)
    total = spent([a, b, c, a])
    assert total == Spent(14400.0, 7200.0, 2, 4)


def test_hours_name_the_untimed_tasks() -> None:
    assert _h(Spent(5400.0, 1.0, 3, 3)) == "1.50"
    assert _h(Spent(5400.0, 1.0, 1, 3)) == "1.50 (2 of 3 untimed)"
    assert _h(Spent(0.0, 0.0, 0, 16)) == "untimed"
    assert _h(Spent()) == "-"


def test_calibrated_seconds_by_hand() -> None:
    from o2o_select.experiments.pipeline import StagePlan, calibrated_seconds

    assert calibrated_seconds({"a": StagePlan(cpu_s=100.0)}) is None  # nothing timed
    plan = {
        # timed: took 30 s where 20 were estimated (x1.5); 100 s estimated still to run
        "a": StagePlan(cpu_s=100.0, timed=2, spent_cpu_s=30.0, estimated_spent_s=20.0),
        # timed: x0.5
        "b": StagePlan(cpu_s=40.0, timed=1, spent_cpu_s=10.0, estimated_spent_s=20.0),
        # untimed: scaled by all stages' ratio, (30 + 10) / (20 + 20) = 1.0
        "c": StagePlan(cpu_s=7.0),
    }
    assert calibrated_seconds(plan) == pytest.approx(100 * 1.5 + 40 * 0.5 + 7 * 1.0)


# -- the compute record kept beside a report ---------------------------------------------------
def _record(**pairs: dict[str, object]) -> dict[str, object]:
    from o2o_select.experiments.measured import COMPUTE_FORMAT

    return {"format": COMPUTE_FORMAT, "pairs": pairs, "datasets": {}}


def _stages(cpu: float) -> dict[str, object]:
    one = {"cpu_s": cpu, "wall_s": cpu / 2, "timed": 1, "tasks": 1}
    return {k: one for k in ("pretrain", "ope", "sweep", "assemble")}


def test_compute_lines_use_a_record_only_for_the_bank_it_was_made_with() -> None:
    from o2o_select.experiments.measured import compute_lines, merge_compute
    from o2o_select.experiments.stages import Pair

    a, b = Pair("E-v0", "medium", 0), Pair("E-v0", "random", 0)
    kept = _record(**{a.label: {"bank_key": "ka", "stages": _stages(900.0)}})
    kept["datasets"] = {"E-v0 s0": {"cpu_s": 1800.0, "wall_s": None, "timed": 1, "tasks": 1}}
    fresh = _record(**{b.label: {"bank_key": "kb", "stages": _stages(450.0)}})
    rec = merge_compute(kept, fresh)  # type: ignore[arg-type]
    lines = "\n".join(compute_lines(rec, {a: "ka", b: "kb"}))
    # 4 stages x 900 s = 1.00 h (wall 0.50 h); 4 x 450 s = 0.50 h; the dataset 0.50 h.
    assert "| E-v0-medium-s0 | 0.25 | 0.25 | 0.25 | 0.25 | 1.00 | 0.50 |" in lines
    assert "| E-v0-random-s0 | 0.12 | 0.12 | 0.12 | 0.12 | 0.50 | 0.25 |" in lines
    assert "In all: 2.00 CPU hours over 9 timed tasks of 9." in lines
    # The same label built with other settings: its old figures are not its own.
    other = "\n".join(compute_lines(rec, {a: "changed", b: "kb"}))
    assert "| E-v0-medium-s0 | - | - | - | - | not recorded | - |" in other
    assert "In all: 1.00 CPU hours over 5 timed tasks of 5." in other


def test_a_page_made_record_keeps_its_pair_wall() -> None:
    from o2o_select.experiments.measured import compute_lines
    from o2o_select.experiments.stages import Pair

    a = Pair("E-v0", "medium", 0)
    st = {k: {"cpu_s": 360.0, "wall_s": None, "timed": 1, "tasks": 1} for k in _stages(0)}
    rec = _record(**{a.label: {"bank_key": "k", "stages": st, "wall_s": 7200.0}})
    assert "| E-v0-medium-s0 | 0.10 | 0.10 | 0.10 | 0.10 | 0.40 | 2.00 |" in "\n".join(
        compute_lines(rec, {a: "k"})
    )


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("{truncated", "not a readable compute record"),
        ('{"format": "other"}', "format"),
        ('{"format": "o2o-compute/1", "pairs": {"P": {"stages": {}}}}', "pairs.P.bank_key"),
        (
            '{"format": "o2o-compute/1", "pairs": {"P": {"bank_key": "k", "stages": {}}}}',
            "pairs.P.stages.pretrain",
        ),
        (
            '{"format": "o2o-compute/1", "datasets": {"E s0": '
            '{"cpu_s": -1, "wall_s": 0, "timed": 0, "tasks": 0}}}',
            "datasets.E s0",
        ),
    ],
)
def test_a_bad_compute_record_is_one_line_naming_the_field(
    tmp_path: Path, text: str, names: str
) -> None:
    from o2o_select.core.errors import O2OError
    from o2o_select.experiments.measured import load_compute

    p = tmp_path / "compute.json"
    p.write_text(text)
    with pytest.raises(O2OError) as e:
        load_compute(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and names in msg and "\n" not in msg


def test_a_missing_record_is_empty(tmp_path: Path) -> None:
    from o2o_select.experiments.measured import load_compute

    assert load_compute(tmp_path / "none.json") == {"pairs": {}, "datasets": {}}


def _stage(cpu_h: float, timed: int = 1, tasks: int = 1) -> dict:
    return {"cpu_s": cpu_h * 3600, "wall_s": None, "timed": timed, "tasks": tasks}


def _pair_rec(cpu_h: float, timed: bool = True) -> dict:
    # All the pair's hours in the sweep; the other stages cost nothing but are timed.
    return {
        "bank_key": "k",
        "stages": {
            "pretrain": _stage(0.0),
            "ope": _stage(0.0),
            "sweep": _stage(cpu_h, timed=1 if timed else 0),
            "assemble": _stage(0.0),
        },
    }


def test_the_projection_of_four_seeds_by_hand() -> None:
    from o2o_select.experiments.measured import project, projection_lines
    from o2o_select.experiments.stages import Pair

    pairs = {Pair("A", "k1", 0): "k", Pair("A", "k2", 0): "k", Pair("B", "k1", 0): "k"}
    record = {
        "pairs": {
            "A-k1-s0": _pair_rec(1.0),
            "A-k2-s0": _pair_rec(2.0),
            "B-k1-s0": _pair_rec(9.0, timed=False),  # partly timed: not a measurement
        },
        "datasets": {"A s0": _stage(0.5)},
    }
    pr = project(record, pairs, seeds=4)
    assert pr is not None
    # A: 2 kinds x 4 seeds x mean 1.5 + 4 datasets x 0.5 = 14; B borrows A's: 1 x 4 x 1.5 + 2 = 8.
    assert pr.cpu_h == pytest.approx(22.0)
    assert (pr.low, pr.high) == (pytest.approx(16.0), pytest.approx(28.0))
    assert pr.banks == 12 and pr.done_h == pytest.approx(3.5)
    assert pr.measured_envs == ("A",) and pr.borrowed_envs == ("B",)
    text = projection_lines(record, pairs)[0]
    assert "**22 CPU hours** (range 16–28" in text and "B has no fully timed bank" in text
    none = {"pairs": {"B-k1-s0": _pair_rec(9.0, timed=False)}, "datasets": {}}
    assert (
        project(none, pairs) is None
        and "no bank is fully timed" in projection_lines(none, pairs)[0]
    )


def test_the_page_projects_every_planned_pair_not_only_the_built_ones() -> None:
    from o2o_select.experiments.measured import compute_lines
    from o2o_select.experiments.stages import Pair

    built = Pair("A", "k1", 0)
    planned = [Pair(e, k, s) for e in ("A", "B") for k in ("k1", "k2") for s in (0, 1)]
    record = {"pairs": {built.label: _pair_rec(1.0)}, "datasets": {"A s0": _stage(0.5)}}
    only_built = "\n".join(compute_lines(record, {built: "k"}))
    every = "\n".join(compute_lines(record, {built: "k"}, planned=planned))
    # Built only: 1 kind x 4 seeds x 1.0 + 4 datasets x 0.5 = 6 over 4 banks.
    assert "(the paper's count; 4 banks and their datasets): **6 CPU hours**" in only_built
    # Planned: 2 envs x 2 kinds x 4 seeds x 1.0 + 2 envs x 4 datasets x 0.5 = 20 over 16.
    assert "(the paper's count; 16 banks and their datasets): **20 CPU hours**" in every
    assert "B has no fully timed bank" in every
    more = "\n".join(compute_lines(record, {built: "k"}, planned=[*planned, Pair("C", "k1", 0)]))
    assert "B, C have no fully timed bank and borrow the measured envs' mean." in more


def test_dataset_env_inverts_dataset_entry_and_names_a_bad_key() -> None:
    from o2o_select.core.errors import O2OError
    from o2o_select.experiments.measured import dataset_entry, dataset_env

    for env, seed in [("HopperBulletEnv-v0", 0), ("My Env s", 12)]:
        assert dataset_env(dataset_entry(env, seed)) == env
    for bad in ["HopperBulletEnv-v0", "HopperBulletEnv-v0 sx", " s1", "Hopper s"]:
        with pytest.raises(O2OError, match="is not 'ENV sSEED'"):
            dataset_env(bad)

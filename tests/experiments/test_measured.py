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

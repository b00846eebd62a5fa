"""The compute figures read from stage markers (hand-made markers, hand-computed sums)."""

from __future__ import annotations

import json
from pathlib import Path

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

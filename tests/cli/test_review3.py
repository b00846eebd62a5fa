"""Issue 22 (third reliability review): each defect reproduced at the CLI or unit level."""

from __future__ import annotations

import pytest

from o2o_select.cli import main


def _err(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_a_second_budget_value_is_a_usage_error_where_one_is_taken(tmp_path, capsys):
    """22.3: ``--budget 100 150`` silently used 150."""
    assert main(["run", "--budget", "100", "150", "--out", str(tmp_path / "r")]) == 2
    assert "got a second one (150)" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    bank = tmp_path / "b.json"
    assert main(["bank", "synth", "-o", str(bank), "--candidates", "2", "--checkpoints", "4"]) == 0
    capsys.readouterr()
    assert main(["bank", "validate", str(bank), "--budget", "100", "150"]) == 2
    assert _err(capsys) == ["error: --budget takes one value here; got a second one (150)"]
    # where several budgets are meant, they still are
    assert main(["replay", str(bank), "--budget", "20", "40", "--strategies", "oe"]) == 0
    assert capsys.readouterr().out.count("budget") >= 2

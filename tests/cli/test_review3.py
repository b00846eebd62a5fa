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


def test_a_gzip_bomb_bank_is_refused_in_one_line(tmp_path, capsys):
    """22.4: 70 MiB of JSON whitespace in a 70 KB .json.gz was decompressed whole."""
    import gzip

    bomb = tmp_path / "bomb.json.gz"
    bomb.write_bytes(gzip.compress(b" " * (70 << 20), compresslevel=9))
    assert bomb.stat().st_size < 200_000
    rc = main(["bank", "validate", str(bomb)])
    err = _err(capsys)
    assert rc in (1, 2) and len(err) == 1 and "expands to more than 64 MiB" in err[0], err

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


def _synth(path, *extra: str) -> None:
    args = ["bank", "synth", "-o", str(path), "--candidates", "3", "--checkpoints", "6"]
    assert main([*args, "--episodes", "2", *extra]) == 0


def test_bank_names_are_escaped_in_tables_and_on_the_terminal(tmp_path, capsys):
    """22.15: names went raw into LaTeX (``\\input`` survived), markdown (``|``) and bank info."""
    import json

    bank = tmp_path / "b.json"
    _synth(bank)
    d = json.loads(bank.read_text())
    d["env"] = r"\input{/etc/passwd}|x"
    d["dataset"] = "d|s\x1b[2J\nnext"
    d["candidates"][0]["name"] = "c\x1b[31mred\x07"
    bank.write_text(json.dumps(d))
    capsys.readouterr()

    assert main(["bank", "info", str(bank)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out
    assert "c\\x1b[31mred\\x07" in out and "d|s\\x1b[2J\\x0anext" in out

    fast = ["-b", "30000", "-s", "1", "--strategies", "ope", "oe", "ft"]
    assert main(["replay", str(bank), *fast, "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert r"\input{" not in tex and r"\textbackslash{}input\{/etc/passwd\}\textbar{}x" in tex
    assert "\x1b" not in tex and "\\x1b" not in tex.replace(r"\textbackslash{}x1b", "")

    assert main(["replay", str(bank), *fast]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("|")]
    widths = {ln.replace("\\|", "").count("|") for ln in rows}
    assert len(widths) == 1, rows  # every row has as many cells as the header
    assert any(r"\\input\{/etc/passwd\}\|x" in ln for ln in rows), rows


def test_an_error_line_shows_control_characters_escaped(tmp_path, capsys):
    """22.15: a path with a newline or an ANSI escape broke the one-line error."""
    bad = tmp_path / "no\x1b[2Jsuch\nbank.json"
    assert main(["bank", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\x1b" not in err and "no\\x1b[2Jsuch\\x0abank" in err


"""``o2o bank synth|validate|info`` and ``o2o plot`` through the real entry point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from o2o_select.cli import main
from o2o_select.core.bank import load_bank

SMALL = ["--candidates", "5", "--checkpoints", "17", "--episodes", "5"]


@pytest.fixture
def bank_file(tmp_path: Path) -> Path:
    out = tmp_path / "b.json.gz"
    assert (
        main(
            [
                "bank",
                "synth",
                "-o",
                str(out),
                "--env",
                "SynthAnt-v0",
                "--dataset",
                "random",
                "--seed",
                "2",
                *SMALL,
            ]
        )
        == 0
    )
    return out


def test_synth_writes_a_bank(bank_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = load_bank(bank_file)
    assert (b.env, b.dataset, b.seed, b.n_candidates, b.n_checkpoints) == (
        "SynthAnt-v0",
        "random",
        2,
        5,
        17,
    )
    assert len(b.candidates[0].checkpoints[0].eval) == 5
    plain = bank_file.with_name("plain.json")
    assert main(["bank", "synth", "-o", str(plain), *SMALL]) == 0
    assert capsys.readouterr().out.strip() == str(plain)
    assert plain.read_bytes()[:1] == b"{"


def test_synth_grid(tmp_path: Path) -> None:
    out = tmp_path / "grid"
    assert (
        main(
            [
                "bank",
                "synth",
                "-o",
                str(out),
                "--grid",
                "--seed",
                "1",
                "--candidates",
                "2",
                "--checkpoints",
                "2",
                "--episodes",
                "2",
            ]
        )
        == 0
    )
    files = sorted(p.name for p in out.iterdir())
    assert len(files) == 16
    assert "SynthHopper-v0-medium-expert-s1.json.gz" in files
    assert "SynthAnt-v0-random-s1.json.gz" in files
    assert main(["bank", "validate", *map(str, sorted(out.iterdir()))]) == 0


def test_validate(bank_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bank", "validate", str(bank_file), "--budget", "160000"]) == 0
    assert f"{bank_file}: ok" in capsys.readouterr().out
    assert main(["bank", "validate", str(bank_file), "--budget", "170000"]) == 1
    assert "needs 18 checkpoints, the bank has 17" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    d = json.loads(json.dumps({"format": "o2o-curve-bank/1", "finetune_steps": 0}))
    bad.write_text(json.dumps(d))
    missing = tmp_path / "missing.json"
    assert main(["bank", "validate", str(bank_file), str(bad), str(missing)]) == 1
    cap = capsys.readouterr()
    assert f"{bank_file}: ok" in cap.out
    assert f"{bad}: finetune_steps must be a positive integer" in cap.err
    assert f"{bad}: candidates must be a non-empty list" in cap.err
    assert f"{missing}: cannot read" in cap.err


def test_info(bank_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bank", "info", str(bank_file), "--budget", "160000"]) == 0
    out = capsys.readouterr().out
    for text in (
        "SynthAnt-v0",
        "random",
        "candidates K    5",
        "checkpoints J   17",
        "AWAC-bsdefault-lrdefault",
        "oracle v*",
        "v_max",
        "shape",
    ):
        assert text in out
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    assert main(["bank", "info", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {broken}: cannot read: not valid JSON")
    assert main(["bank", "info", str(tmp_path / "none.json")]) == 2


def test_plot(bank_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    assert main(["plot", str(bank_file)]) == 0
    assert (bank_file.parent / "b.png").read_bytes()[:4] == b"\x89PNG"
    out = tmp_path / "fig.png"
    assert main(["plot", str(bank_file), "-o", str(out), "--budget", "80000"]) == 0
    assert out.exists()
    assert main(["plot", str(bank_file), "--budget", "999999"]) == 2


def test_synth_grid_bank_seeds(tmp_path):
    from o2o_select.cli import main

    assert (
        main(
            [
                "bank",
                "synth",
                "--grid",
                "--bank-seeds",
                "2",
                "--seed",
                "5",
                "--candidates",
                "3",
                "--checkpoints",
                "3",
                "--episodes",
                "2",
                "-o",
                str(tmp_path / "g"),
            ]
        )
        == 0
    )
    names = sorted(p.name for p in (tmp_path / "g").iterdir())
    assert (
        len(names) == 32
        and "SynthAnt-v0-medium-s5.json.gz" in names
        and "SynthAnt-v0-medium-s6.json.gz" in names
    )
    assert main(["bank", "synth", "--grid", "--bank-seeds", "0", "-o", str(tmp_path / "h")]) == 2

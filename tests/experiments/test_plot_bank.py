"""plot_bank draws a PNG of a bank's value curves."""

from __future__ import annotations

from pathlib import Path

import pytest

from o2o_select.core.bank import bank_from_dict, bank_to_dict
from o2o_select.core.errors import BankError
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.plots import plot_bank

pytest.importorskip("matplotlib")

PNG = b"\x89PNG\r\n\x1a\n"


def test_plot_bank_writes_png(tmp_path: Path) -> None:
    bank = synth_bank("SynthWalker2D-v0", "random", n_checkpoints=9, episodes_per_checkpoint=10)
    out = plot_bank(bank, tmp_path / "curves.png")
    assert out == tmp_path / "curves.png"
    assert out.read_bytes()[:8] == PNG and out.stat().st_size > 10_000


def test_plot_bank_with_budget(tmp_path: Path) -> None:
    bank = synth_bank(n_candidates=5, n_checkpoints=17, episodes_per_checkpoint=10)
    out = plot_bank(bank, tmp_path / "b.png", budget=160_000)
    assert out.read_bytes()[:8] == PNG
    with pytest.raises(BankError, match="needs 18 checkpoints"):
        plot_bank(bank, tmp_path / "c.png", budget=170_000)


def test_plot_bank_without_algo_or_names(tmp_path: Path) -> None:
    d = bank_to_dict(synth_bank(n_candidates=3, n_checkpoints=2, episodes_per_checkpoint=2))
    for k, c in enumerate(d["candidates"]):
        c.update(algo="", name=f"policy{k}")
    d["env"] = d["dataset"] = ""
    d.pop("seed")
    out = plot_bank(bank_from_dict(d, "x.json"), tmp_path / "d.png")
    assert out.read_bytes()[:8] == PNG

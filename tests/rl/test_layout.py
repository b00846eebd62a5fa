"""Checkpoint file names: one layout object for the live arena, export and resume."""

from __future__ import annotations

from pathlib import Path

from o2o_select.rl.pool import CheckpointLayout


def _touch(p: Path) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("")


def test_names_of_pretrained_and_fine_tuned_checkpoints(tmp_path: Path) -> None:
    c = CheckpointLayout(tmp_path).candidate("IQL-a")
    assert c.policy(0) == tmp_path / "IQL-a" / "pretrained.d3"
    assert c.record(0) == tmp_path / "IQL-a" / "meta.json"
    assert c.policy(3) == tmp_path / "IQL-a" / "ft_3.d3"
    assert c.record(3) == tmp_path / "IQL-a" / "ft_3.json"
    assert c.buffer(3) == tmp_path / "IQL-a" / "ft_3.buffer.h5"


def test_latest_needs_an_unbroken_chain_of_committed_checkpoints(tmp_path: Path) -> None:
    c = CheckpointLayout(tmp_path).candidate("a")
    assert c.latest() == 0 and not c.complete(0)
    for j in (1, 2):
        _touch(c.policy(j))
        _touch(c.record(j))
    _touch(c.policy(3))  # no ft_3.json: not committed
    _touch(c.policy(4))
    _touch(c.record(4))  # after a gap: not reachable
    assert c.latest() == 2 and not c.complete(3) and c.complete(4)
    _touch(c.policy(0))
    assert c.complete(0)  # a pretrained policy needs no record


def test_finetuned_files_lists_every_ft_file_with_its_iteration(tmp_path: Path) -> None:
    lay = CheckpointLayout(tmp_path)
    assert list(lay.finetuned_files()) == []
    for rel in ("b/ft_2.d3", "a/ft_10.buffer.h5", "a/ft_1.json", "a/pretrained.d3", "a/ft_x.d3"):
        _touch(tmp_path / rel)
    assert [(n, j, p.name) for n, j, p in lay.finetuned_files()] == [
        ("a", 1, "ft_1.json"),
        ("a", 10, "ft_10.buffer.h5"),
        ("b", 2, "ft_2.d3"),
    ]

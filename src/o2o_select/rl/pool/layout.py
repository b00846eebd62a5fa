"""Where a candidate's policies live on disk: the one owner of checkpoint file names.

A candidates folder holds one folder per candidate::

    <name>/pretrained.d3 (+ .sha256), meta.json, ope.json     pi^i_0, from pretraining
    <name>/ft_<j>.d3 (+ .sha256), ft_<j>.buffer.h5            pi^i_j after j fine-tuning iterations
    <name>/ft_<j>.json                                        written last: the commit mark

The live arena writes and reads these, ``o2o export`` finds a policy with
them, and a resumed run checks every ``ft_<j>`` file against its journal;
all three go through :class:`CheckpointLayout`, so no other code spells a
checkpoint's file name.  Imports nothing heavy (no torch, no d3rlpy).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

PRETRAINED = "pretrained.d3"
META = "meta.json"
#: Files of a pretrained candidate that a strategy's own copy of the pool shares.
PRETRAINED_FILES = (PRETRAINED + ".sha256", PRETRAINED, META, "ope.json")
_FINETUNED = re.compile(r"ft_(\d+)\..+")


def candidate_dir(out_dir: str | Path, name: str) -> Path:
    """``out_dir/<name>``."""
    return Path(out_dir) / name


@dataclass(frozen=True)
class CandidateFiles:
    """The checkpoint files of one candidate, in ``folder``."""

    folder: Path

    def policy(self, j: int) -> Path:
        """The ``.d3`` of ``pi^i_j`` (``pretrained.d3`` for ``j = 0``)."""
        return self.folder / (PRETRAINED if j == 0 else f"ft_{j}.d3")

    def record(self, j: int) -> Path:
        """Checkpoint ``j``'s JSON record (``meta.json`` for ``j = 0``); the commit mark."""
        return self.folder / (META if j == 0 else f"ft_{j}.json")

    def buffer(self, j: int) -> Path:
        """The online episodes fine-tuning iteration ``j`` added."""
        return self.folder / f"ft_{j}.buffer.h5"

    def complete(self, j: int) -> bool:
        """Whether checkpoint ``j`` is on disk in full (a fine-tuned one needs its record)."""
        return self.policy(j).is_file() and (j == 0 or self.record(j).is_file())

    def latest(self) -> int:
        """The highest ``j`` with a complete ``ft_1 .. ft_j`` chain on disk (0 if none)."""
        j = 0
        while self.complete(j + 1):
            j += 1
        return j


@dataclass(frozen=True)
class CheckpointLayout:
    """A candidates folder (``candidates/`` of a run, or of one strategy's online stage)."""

    root: Path

    def candidate(self, name: str) -> CandidateFiles:
        """The files of candidate ``name``."""
        return CandidateFiles(candidate_dir(self.root, name))

    def finetuned_files(self) -> Iterator[tuple[str, int, Path]]:
        """Every ``ft_<j>.*`` file under the root: ``(candidate, j, path)``, sorted by path."""
        if not self.root.is_dir():
            return
        for f in sorted(self.root.glob("*/ft_*")):
            m = _FINETUNED.fullmatch(f.name)
            if m is not None:
                yield f.parent.name, int(m.group(1)), f

"""What an experiment folder's stages cost, read from their ``.done.json`` markers.

Every stage task records the wall and CPU seconds of the attempt that finished it
(``wall_s``, ``cpu_s``; :mod:`o2o_select.experiments.stages`).  Markers written before
that was recorded count as *untimed*: the totals below say how many tasks they cover, so
a partly timed folder is never reported as cheaper than it was without saying so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from o2o_select.experiments.stages import MARKER, Pair


@dataclass(frozen=True)
class Spent:
    """Seconds recorded by a set of stage markers."""

    cpu_s: float = 0.0
    wall_s: float = 0.0
    timed: int = 0
    tasks: int = 0

    def __add__(self, other: Spent) -> Spent:
        return Spent(
            self.cpu_s + other.cpu_s,
            self.wall_s + other.wall_s,
            self.timed + other.timed,
            self.tasks + other.tasks,
        )


def info_seconds(info: Any) -> Spent:
    """The seconds a marker's ``info`` records (one task; untimed if it records none)."""
    try:
        return Spent(float(info["cpu_s"]), float(info["wall_s"]), 1, 1)
    except (KeyError, TypeError, ValueError):
        return Spent(tasks=1)


def marker_seconds(path: Path) -> Spent:
    """The seconds one marker file records (an unreadable or untimed marker: untimed)."""
    try:
        info = json.loads(path.read_text()).get("info", {})
    except (OSError, ValueError, AttributeError):
        return Spent(tasks=1)
    return info_seconds(info)


def spent(markers: list[Path]) -> Spent:
    """The sum of :func:`marker_seconds` over ``markers``."""
    total = Spent()
    for m in markers:
        total = total + marker_seconds(m)
    return total


def pair_spent(root: Path, cfg: Any, p: Pair) -> dict[str, Spent]:
    """Pair ``p``'s recorded seconds by stage: ``pretrain``, ``ope``, ``sweep``, ``assemble``."""
    from o2o_select.experiments.pipeline import Layout

    lay = Layout(root, cfg)
    cands = lay.candidates_dir(p)
    bank = lay.bank_dir(p)
    return {
        "pretrain": spent(sorted(cands.glob(f"*/.pretrain{MARKER}"))),
        "ope": spent(sorted(cands.glob(f"*/.ope{MARKER}"))),
        "sweep": spent(sorted((bank / "records").glob(f".*{MARKER}"))),
        "assemble": spent([bank / MARKER] if (bank / MARKER).is_file() else []),
    }


def dataset_spent(root: Path, cfg: Any, env: str, seed: int) -> Spent:
    """The recorded seconds of the dataset stage of ``(env, seed)`` (all its kinds)."""
    from o2o_select.experiments.pipeline import Layout

    m = Layout(root, cfg).dataset_dir(env, seed) / MARKER
    return spent([m] if m.is_file() else [])


def _h(s: Spent) -> str:
    """CPU hours of ``s``, with the untimed tasks named (``untimed``: none of them is timed)."""
    if s.timed == 0:
        return "untimed" if s.tasks else "-"
    text = f"{s.cpu_s / 3600:.2f}"
    return text if s.timed == s.tasks else f"{text} ({s.tasks - s.timed} of {s.tasks} untimed)"


def compute_lines(root: Path, cfg: Any, pairs: list[Pair]) -> list[str]:
    """The results page's section on compute: CPU hours per bank and stage, and the total."""
    rows = [
        "| bank | pretraining | OPE | sweep | assembly | bank total | wall (sum of tasks) |",
        "|---|---|---|---|---|---|---|",
    ]
    total = Spent()
    for p in pairs:
        by = pair_spent(root, cfg, p)
        s = by["pretrain"] + by["ope"] + by["sweep"] + by["assemble"]
        total = total + s
        cells = " | ".join(_h(by[k]) for k in ("pretrain", "ope", "sweep", "assemble"))
        wall = f"{s.wall_s / 3600:.2f}" if s.timed else "-"
        rows.append(f"| {p.label} | {cells} | {_h(s)} | {wall} |")
    data = Spent()
    dl = ["| datasets (env, seed) | CPU hours |", "|---|---|"]
    for env, seed in sorted({(p.env, p.seed) for p in pairs}):
        d = dataset_spent(root, cfg, env, seed)
        data = data + d
        dl.append(f"| {env} s{seed} | {_h(d)} |")
    everything = total + data
    return [
        "## Compute",
        "",
        "CPU hours recorded by each stage task (`cpu_s` of its `.done.json`: the process's CPU "
        "time in the attempt that finished it, so a resumed task undercounts). Tasks finished "
        "before the timing was recorded are counted as untimed.",
        "",
        *rows,
        "",
        *dl,
        "",
        f"In all: {everything.cpu_s / 3600:.2f} CPU hours over {everything.timed} timed tasks "
        f"of {everything.tasks}.",
        "",
    ]

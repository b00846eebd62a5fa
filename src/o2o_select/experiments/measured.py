"""What an experiment folder's stages cost, read from their ``.done.json`` markers.

Every stage task records the wall and CPU seconds of the attempt that finished it
(``wall_s``, ``cpu_s``; :mod:`o2o_select.experiments.stages`).  Markers written before
that was recorded count as *untimed*: the totals below say how many tasks they cover, so
a partly timed folder is never reported as cheaper than it was without saying so.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from o2o_select.core.errors import O2OError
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


def marker_info(path: Path) -> Any:
    """A marker file's ``info`` (``{}`` if the file is unreadable or records none)."""
    try:
        return json.loads(path.read_text()).get("info", {})
    except (OSError, ValueError, AttributeError):
        return {}


def marker_seconds(path: Path) -> Spent:
    """The seconds one marker file records (an unreadable or untimed marker: untimed)."""
    return info_seconds(marker_info(path))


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


# -- the compute record kept beside a report ------------------------------------------------
#: A report folder keeps what its banks cost in this file, because run folders (and their
#: markers) are not committed: a report remade from another run folder, or from the banks
#: already in the report, keeps the CPU hours of the banks it did not rebuild.
COMPUTE_FILE = "compute.json"
COMPUTE_FORMAT = "o2o-compute/1"
#: The per-pair stages a compute record holds.
COMPUTE_STAGES = ("pretrain", "ope", "sweep", "assemble")


def dataset_entry(env: str, seed: int) -> str:
    """The key of an (env, seed)'s dataset in a compute record's ``datasets``."""
    return f"{env} s{seed}"


def dataset_env(key: str) -> str:
    """The env of dataset key ``key``: the inverse of :func:`dataset_entry` on its env.

    Raises
    ------
    O2OError
        When ``key`` is not ``"ENV sSEED"`` with an integer seed.
    """
    env, sep, seed = key.rpartition(" s")
    if not sep or not env or not seed.isdigit():
        raise O2OError(f"datasets: key {key!r} is not 'ENV sSEED'")
    return env


def spent_to_json(s: Spent) -> dict[str, Any]:
    """``s`` as a JSON object."""
    return {"cpu_s": s.cpu_s, "wall_s": s.wall_s, "timed": s.timed, "tasks": s.tasks}


def spent_from_json(d: Any, where: str) -> Spent:
    """The :class:`Spent` of JSON object ``d``; ``where`` names it in the error.

    ``wall_s`` may be ``null`` (not recorded): it reads as NaN.
    """
    try:
        wall = float("nan") if d["wall_s"] is None else float(d["wall_s"])
        s = Spent(float(d["cpu_s"]), wall, int(d["timed"]), int(d["tasks"]))
    except (KeyError, TypeError, ValueError) as e:
        raise O2OError(f"{where}: expected cpu_s, wall_s, timed and tasks ({e})") from None
    if s.cpu_s < 0 or s.wall_s < 0 or not 0 <= s.timed <= s.tasks:
        raise O2OError(f"{where}: needs cpu_s, wall_s >= 0 and 0 <= timed <= tasks, got {d}")
    return s


def measured_compute(
    root: Path, cfg: Any, pairs: dict[Pair, str]
) -> dict[str, dict[str, dict[str, Any]]]:
    """The compute record of ``pairs`` (pair -> its bank key) from ``root``'s markers.

    ``{"pairs": {label: {"bank_key", "stages": {stage: spent}}}, "datasets": {"ENV sSEED":
    spent}}``; a dataset without a marker in ``root`` is left out.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {"pairs": {}, "datasets": {}}
    for p, key in pairs.items():
        by = pair_spent(root, cfg, p)
        out["pairs"][p.label] = {
            "bank_key": key,
            "stages": {k: spent_to_json(by[k]) for k in COMPUTE_STAGES},
        }
    for env, seed in sorted({(p.env, p.seed) for p in pairs}):
        d = dataset_spent(root, cfg, env, seed)
        if d.tasks:
            out["datasets"][dataset_entry(env, seed)] = spent_to_json(d)
    return out


def load_compute(path: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """A report's compute record (empty where the file does not exist); checked as read."""
    if not path.is_file():
        return {"pairs": {}, "datasets": {}}
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise O2OError(f"{path}: not a readable compute record ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != COMPUTE_FORMAT:
        raise O2OError(f"{path}: format: expected {COMPUTE_FORMAT!r}")
    out: dict[str, dict[str, dict[str, Any]]] = {"pairs": {}, "datasets": {}}
    for label, rec in dict(doc.get("pairs", {})).items():
        if not isinstance(rec, dict) or not isinstance(rec.get("bank_key"), str):
            raise O2OError(f"{path}: pairs.{label}.bank_key: expected a string")
        for k in COMPUTE_STAGES:
            spent_from_json(rec.get("stages", {}).get(k), f"{path}: pairs.{label}.stages.{k}")
        w = rec.get("wall_s")
        if w is not None and (not isinstance(w, int | float) or w < 0):
            raise O2OError(f"{path}: pairs.{label}.wall_s: expected seconds >= 0, got {w!r}")
        out["pairs"][label] = rec
    for name, d in dict(doc.get("datasets", {})).items():
        spent_from_json(d, f"{path}: datasets.{name}")
        out["datasets"][name] = d
    return out


def merge_compute(
    kept: dict[str, dict[str, dict[str, Any]]], fresh: dict[str, dict[str, dict[str, Any]]]
) -> dict[str, Any]:
    """``kept`` updated by ``fresh`` (markers read now win), as the file's JSON document."""
    return {
        "format": COMPUTE_FORMAT,
        "pairs": dict(sorted({**kept["pairs"], **fresh["pairs"]}.items())),
        "datasets": dict(sorted({**kept["datasets"], **fresh["datasets"]}.items())),
    }


def compute_lines(
    record: dict[str, Any], pairs: dict[Pair, str], planned: Collection[Pair] | None = None
) -> list[str]:
    """The results page's section on compute: CPU hours per bank and stage, and the total.

    ``record`` is a compute record (:func:`merge_compute`); ``pairs`` maps each reported pair
    to its bank's key, and a recorded entry counts only for the bank it was recorded with.
    ``planned`` is every pair of the suite's config (default: the reported ones): the
    projection covers all of them, not only those built so far.
    """
    rows = [
        "| bank | pretraining | OPE | sweep | assembly | bank total | wall (sum of tasks) |",
        "|---|---|---|---|---|---|---|",
    ]
    total = Spent()
    for p, key in pairs.items():
        rec = record["pairs"].get(p.label)
        if rec is None or rec["bank_key"] != key:
            rows.append(f"| {p.label} | - | - | - | - | not recorded | - |")
            continue
        by = {
            k: spent_from_json(rec["stages"][k], f"pairs.{p.label}.stages.{k}")
            for k in COMPUTE_STAGES
        }
        s = by["pretrain"] + by["ope"] + by["sweep"] + by["assemble"]
        total = total + s
        cells = " | ".join(_h(by[k]) for k in COMPUTE_STAGES)
        # A record made from a page keeps the page's pair total (its stages' walls are lost).
        w = float(rec["wall_s"]) if rec.get("wall_s") is not None else s.wall_s
        wall = f"{w / 3600:.2f}" if s.timed and math.isfinite(w) else "-"
        rows.append(f"| {p.label} | {cells} | {_h(s)} | {wall} |")
    data = Spent()
    dl = ["| datasets (env, seed) | CPU hours |", "|---|---|"]
    for env, seed in sorted({(p.env, p.seed) for p in pairs}):
        name = dataset_entry(env, seed)
        got = record["datasets"].get(name)
        d = spent_from_json(got, f"datasets.{name}") if got is not None else Spent()
        data = data + d
        dl.append(f"| {name} | {_h(d) if got is not None else 'not recorded'} |")
    everything = total + data
    return [
        "## Compute",
        "",
        "CPU hours recorded by each stage task (`cpu_s` of its `.done.json`: the process's CPU "
        "time in the attempt that finished it, so a resumed task undercounts). Tasks finished "
        "before the timing was recorded are counted as untimed. Banks not rebuilt in this run "
        f"folder keep the figures recorded when they were built (`{COMPUTE_FILE}` beside "
        "this page).",
        "",
        *rows,
        "",
        *dl,
        "",
        f"In all: {everything.cpu_s / 3600:.2f} CPU hours over {everything.timed} timed tasks "
        f"of {everything.tasks}.",
        "",
        *projection_lines(record, pairs if planned is None else planned),
    ]


@dataclass(frozen=True)
class Projection:
    """CPU hours of ``seeds`` seeds of every (env, kind) of a suite, from measured banks.

    ``cpu_h`` uses each env's mean fully timed bank (and dataset); ``low`` / ``high`` its
    cheapest / dearest one, so the range shows the spread of the measurements, not a CI.
    """

    seeds: int
    banks: int
    cpu_h: float
    low: float
    high: float
    done_h: float
    measured_envs: tuple[str, ...]
    borrowed_envs: tuple[str, ...]


def _fully_timed(rec: dict[str, Any]) -> float | None:
    """A recorded pair's CPU hours when every task of every stage was timed, else ``None``."""
    s = Spent()
    for k in COMPUTE_STAGES:
        s = s + spent_from_json(rec["stages"][k], k)
    return s.cpu_s / 3600 if s.tasks and s.timed == s.tasks else None


def project(record: dict[str, Any], pairs: Collection[Pair], seeds: int = 4) -> Projection | None:
    """What ``seeds`` seeds of every (env, kind) in ``pairs`` cost, from the fully timed banks.

    Each env's bank cost is the mean of its fully timed banks (any kind, any seed: the kinds
    of one env cost alike, as the table above shows), and its dataset cost the mean of its
    timed datasets; an env with none borrows the mean over the measured envs.  ``None`` when
    no bank is fully timed.
    """
    per_env: dict[str, list[float]] = {}
    for p in pairs:
        rec = record["pairs"].get(p.label)
        h = _fully_timed(rec) if rec is not None else None
        if h is not None:
            per_env.setdefault(p.env, []).append(h)
    if not per_env:
        return None
    ds_env: dict[str, list[float]] = {}
    for name, d in record["datasets"].items():
        sp = spent_from_json(d, name)
        if sp.tasks and sp.timed == sp.tasks:
            ds_env.setdefault(dataset_env(name), []).append(sp.cpu_s / 3600)
    every = [h for hs in per_env.values() for h in hs]
    every_ds = [h for hs in ds_env.values() for h in hs] or [0.0]
    kinds: dict[str, set[str]] = {}
    for p in pairs:
        kinds.setdefault(p.env, set()).add(p.kind)
    mid = low = high = 0.0
    for env, ks in kinds.items():
        hs = per_env.get(env, every)
        ds = ds_env.get(env, every_ds)
        n = len(ks) * seeds
        mid += n * sum(hs) / len(hs) + seeds * sum(ds) / len(ds)
        low += n * min(hs) + seeds * min(ds)
        high += n * max(hs) + seeds * max(ds)
    done = sum(every) + sum(h for hs in ds_env.values() for h in hs)
    return Projection(
        seeds=seeds,
        banks=sum(len(k) for k in kinds.values()) * seeds,
        cpu_h=mid,
        low=low,
        high=high,
        done_h=done,
        measured_envs=tuple(sorted(per_env)),
        borrowed_envs=tuple(sorted(set(kinds) - set(per_env))),
    )


def projection_lines(record: dict[str, Any], pairs: Collection[Pair], seeds: int = 4) -> list[str]:
    """The Compute section's closing paragraph: what the paper's seed count would cost here."""
    pr = project(record, pairs, seeds)
    if pr is None:
        return ["Projection: no bank is fully timed yet, so none is made.", ""]
    borrowed = (
        f" {', '.join(pr.borrowed_envs)} "
        + (
            "has no fully timed bank and borrows"
            if len(pr.borrowed_envs) == 1
            else "have no fully timed bank and borrow"
        )
        + " the measured envs' mean."
        if pr.borrowed_envs
        else ""
    )
    return [
        f"Projection for {pr.seeds} seeds of every pair of the suite (the paper's count; "
        f"{pr.banks} banks and their datasets): **{pr.cpu_h:.0f} CPU hours** "
        f"(range {pr.low:.0f}–{pr.high:.0f}: every env's cheapest to dearest measured bank), about "
        f"{pr.cpu_h / 2 / 24:.1f} days on a 2-core machine with both cores busy; the fully "
        f"timed banks and datasets above account for {pr.done_h:.1f} of them.{borrowed}",
        "",
    ]

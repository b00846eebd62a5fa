"""Keep what a bank was made from: its dataset and pretrained pool, in files that outlive a run.

A bank records what each candidate *did*; an off-policy estimate invented later needs what
it was made *from*: the dataset and the 16 pretrained candidates.  Run folders do not
outlive the machine they were built on, and rebuilding a pool does not reproduce it (the
behaviour SAC is not bit-reproducible across machines and thread counts), so
:func:`keep_pair` copies both into a small folder meant to be committed beside the banks::

    KEEP/<ENV>-<KIND>-s<SEED>/
        kept.json            format, pair, the dataset's and pool's keys, every file's sha256
        SHA256SUMS           the same digests, for ``sha256sum -c``
        dataset.d3buf        the d3rlpy buffer the pool was trained and evaluated on
        candidates/<name>.pt + .json
                             each pretrained candidate's networks in the safe format
                             (``torch.load(weights_only=True)``; no optimiser state)

:func:`load_kept` refuses a folder whose files differ from ``kept.json``'s record.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_copy, atomic_write_text, sha256_file

KEEP_FORMAT = "o2o-kept-pair/1"
MANIFEST = "kept.json"
SUMS = "SHA256SUMS"
DATASET = "dataset.d3buf"


@dataclass(frozen=True)
class KeptCandidate:
    """One kept pretrained candidate: its name and safe-format weights (``.pt``)."""

    name: str
    weights: Path


@dataclass(frozen=True)
class KeptPair:
    """A verified kept folder (what :func:`load_kept` returns)."""

    folder: Path
    env: str
    kind: str
    seed: int
    dataset: Path
    candidates: tuple[KeptCandidate, ...]
    dataset_key: str
    pool_key: str

    @property
    def label(self) -> str:
        """``ENV-KIND-sSEED``, the bank's file name without ``.json.gz``."""
        return f"{self.env}-{self.kind}-s{self.seed}"


def keep_pair(
    folder: Path,
    env: str,
    kind: str,
    seed: int,
    dataset: Path,
    candidates: Sequence[tuple[str, Path]],
    dataset_key: str,
    pool_key: str,
) -> Path:
    """Write a kept folder for one pair; idempotent (an identical kept folder is left alone).

    Parameters
    ----------
    folder
        The kept folder to write (``KEEP/<label>``).
    dataset
        The pair's d3rlpy buffer file.
    candidates
        ``(name, pretrained .d3 path)`` per candidate, in pool order.
    dataset_key, pool_key
        The stage keys the files were made under (recorded, checked by whoever attaches).

    Returns
    -------
    Path
        ``folder / kept.json``.
    """
    from o2o_select.rl.pool import load_d3, save_safe

    man = folder / MANIFEST
    if man.is_file():
        try:
            old = load_kept(folder)
        except O2OError:
            old = None
        if old is not None and (old.dataset_key, old.pool_key) == (dataset_key, pool_key):
            return man
    folder.mkdir(parents=True, exist_ok=True)
    man.unlink(missing_ok=True)  # written last: its presence means the folder is complete
    atomic_copy(dataset, folder / DATASET)
    (folder / "candidates").mkdir(exist_ok=True)
    for name, ckpt in candidates:
        save_safe(load_d3(ckpt, required=True), folder / "candidates" / f"{name}.pt",
                  networks_only=True)  # fmt: skip
    files = [DATASET] + [f"candidates/{n}{ext}" for n, _ in candidates for ext in (".pt", ".json")]
    digests = {f: sha256_file(folder / f) for f in files}
    atomic_write_text(folder / SUMS, "".join(f"{d}  {f}\n" for f, d in digests.items()))
    doc: dict[str, Any] = {
        "format": KEEP_FORMAT,
        "env": env,
        "kind": kind,
        "seed": int(seed),
        "dataset_key": dataset_key,
        "pool_key": pool_key,
        "candidates": [n for n, _ in candidates],
        "files": digests,
        "bytes": sum((folder / f).stat().st_size for f in files),
    }
    atomic_write_text(man, json.dumps(doc, indent=1) + "\n")
    return man


def load_kept(folder: str | Path) -> KeptPair:
    """Read and verify a kept folder.

    Raises
    ------
    O2OError
        No or malformed ``kept.json``, a file it lists that is missing, or one whose
        sha256 differs from its record (one line naming the file).
    """
    folder = Path(folder)
    man = folder / MANIFEST
    try:
        doc = json.loads(man.read_text())
    except (OSError, ValueError, RecursionError) as e:
        raise O2OError(f"{man}: not a readable kept folder ({type(e).__name__})") from None
    if not isinstance(doc, dict) or doc.get("format") != KEEP_FORMAT:
        raise O2OError(f"{man}: not an {KEEP_FORMAT} manifest")
    files, names = doc.get("files"), doc.get("candidates")
    if (
        not isinstance(files, dict)
        or not isinstance(names, list)
        or not all(isinstance(n, str) and n and "/" not in n for n in names)
        or DATASET not in files
    ):
        raise O2OError(f"{man}: field 'files' or 'candidates' is malformed")
    for rel, want in files.items():
        p = folder / str(rel)
        if ".." in Path(str(rel)).parts or not p.is_file():
            raise O2OError(f"{p}: listed in {MANIFEST} but missing")
        if sha256_file(p) != want:
            raise O2OError(f"{p}: sha256 differs from the one recorded in {MANIFEST}")
    cands = []
    for n in names:
        if f"candidates/{n}.pt" not in files or f"candidates/{n}.json" not in files:
            raise O2OError(f"{man}: candidate {n!r} has no recorded weights")
        cands.append(KeptCandidate(n, folder / "candidates" / f"{n}.pt"))
    try:
        return KeptPair(folder, str(doc["env"]), str(doc["kind"]), int(doc["seed"]),
                        folder / DATASET, tuple(cands), str(doc["dataset_key"]),
                        str(doc["pool_key"]))  # fmt: skip
    except (KeyError, TypeError, ValueError):
        raise O2OError(f"{man}: field env, kind, seed, dataset_key or pool_key missing") from None


def keep_experiment(root: Path, cfg: Any, pairs: Sequence[Any], dest: Path) -> list[Path]:
    """Keep every pair of ``pairs`` whose dataset and pretrained pool are finished.

    Returns the kept folders written or confirmed; pairs still being built are skipped.
    """
    from o2o_select.experiments.expconfig import dataset_key, pool_key
    from o2o_select.experiments.pipeline import Layout, _specs
    from o2o_select.rl.pool import PRETRAINED

    lay, specs, out = Layout(root, cfg), _specs(cfg), []
    for p in pairs:
        ckpts = [(s.name, lay.candidates_dir(p) / s.name / PRETRAINED) for s in specs]
        if not lay.buffer(p).is_file() or not all(c.is_file() for _, c in ckpts):
            continue
        out.append(
            keep_pair(dest / p.label, p.env, p.kind, p.seed, lay.buffer(p), ckpts,
                      dataset_key(cfg, p.env, p.seed), pool_key(cfg, p.env, p.kind, p.seed))
            .parent
        )  # fmt: skip
    return out

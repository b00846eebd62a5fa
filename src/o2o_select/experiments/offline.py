"""The offline stage of Algorithm 1, resumable in a run folder.

1. the dataset ``D`` (loaded from a file, or made the D4RL way for a kind);
2. ``K`` candidates pretrained on ``D`` (one checkpoint each);
3. OPE of every candidate (FQE and the candidate's own critic);
4. ``v_B``, the dataset's mean episode return.

Per-candidate work (2, 3) runs through :func:`o2o_select.rl.scale.map_tasks`:
in-process, on a local Ray, or on a cluster.  Everything already in the run
folder is reused, never recomputed.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from o2o_select.core.checks import check_hidden_sizes, check_positive_int, check_seed
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import (
    atomic_output,
    atomic_write_text,
    check_sha256,
    read_input_bytes,
    record_sha256,
)
from o2o_select.logging import get_logger, progress_enabled
from o2o_select.rl.datasets.config import DatasetConfig
from o2o_select.rl.pool.layout import CheckpointLayout
from o2o_select.rl.scale import ScaleConfig, map_tasks

#: Folder layout inside a run folder.
CANDIDATES = "candidates"
DATASET_FILE = "dataset.h5"  # D4RL-format copy of a dataset the run made itself
BUFFER_FILE = "offline.d3buf"  # d3rlpy dump of D, for tasks on other processes
IDENTITY_FILE = "dataset-identity.json"  # what D was built from, checked on reuse
HELD_FILE = "offline.d3buf.json"  # D's provenance, format and source: resume needs no file


@dataclass(frozen=True, kw_only=True)
class PoolSettings:
    """How every candidate is pretrained and scored offline: the one home of these keys.

    ``hidden_units`` / ``batch_size`` replace d3rlpy's defaults for every candidate
    (``None`` keeps them, as the paper does; tiny demos shrink them);
    ``pretrain_steps`` is the paper's 200K; ``ope_steps`` and ``fqe_hidden`` are
    FQE's; ``ope_key`` is the estimate that ranks the pool (``fqe-bounded``, chosen
    by ``benchmarks/ope_study.py``).  ``o2o run`` / ``o2o bank build``'s
    ``[offline]`` (:class:`OfflineConfig`) and ``o2o experiment``'s ``[pool]``
    (:class:`~o2o_select.experiments.expconfig.PoolConfig`) both extend this class,
    so their keys are the same flat keys with the same defaults, declared here once.
    Keyword-only, so a subclass's own positional fields may come first.
    """

    hidden_units: tuple[int, ...] | None = None
    batch_size: int | None = None
    pretrain_steps: int = 200_000
    ope_steps: int = 100_000
    fqe_hidden: tuple[int, ...] = (256, 256)
    ope_key: str = "fqe-bounded"

    def __post_init__(self) -> None:
        from o2o_select.rl.ope import check_ranking_key

        check_ranking_key(self.ope_key)
        for name in ("pretrain_steps", "ope_steps"):
            check_positive_int(getattr(self, name), name)
        if self.batch_size is not None:
            check_positive_int(self.batch_size, "batch_size")
        for name in ("hidden_units", "fqe_hidden"):
            if getattr(self, name) is not None:
                check_hidden_sizes(getattr(self, name), name)


@dataclass(frozen=True)
class _OfflineSource:
    """:class:`OfflineConfig`'s own keys: where ``D`` and the candidates come from.

    A base of its own only so that these keys come first in ``[offline]`` (the
    order of ``o2o config show`` and ``config.json``), before
    :class:`PoolSettings`' keys.
    """

    env: str
    dataset: str
    seed: int = 0
    dataset_size: int = DatasetConfig.n_transitions
    sac_steps: int = DatasetConfig.sac_steps
    sac_hidden: tuple[int, ...] = DatasetConfig.sac_hidden
    pool: str | None = None


@dataclass(frozen=True)
class OfflineConfig(PoolSettings, _OfflineSource):
    """Settings of the offline stage (``o2o run`` records them in ``config.json``).

    ``dataset`` is a file (D4RL/Minari HDF5 or a d3rlpy dump) or a kind
    (``random``, ``medium``, ``medium-replay``, ``medium-expert``, ``expert``)
    made with a behaviour SAC of ``sac_steps`` steps and ``dataset_size``
    transitions.  ``pool`` is a pool file (JSON/TOML) or ``None`` for the
    paper's 16-candidate grid; pretraining and OPE are :class:`PoolSettings`'
    keys (``hidden_units``, ``batch_size``, ``pretrain_steps``, ``ope_steps``,
    ``fqe_hidden``, ``ope_key``), flat in the ``[offline]`` table as before.
    """

    def __post_init__(self) -> None:
        from o2o_select.rl.envs import check_env_id

        check_env_id(self.env)
        super().__post_init__()
        for name in ("dataset_size", "sac_steps"):
            check_positive_int(getattr(self, name), name)
        check_seed(self.seed, "seed")
        check_hidden_sizes(self.sac_hidden, "sac_hidden")


@dataclass
class OfflineResult:
    """What the online stage needs from the offline one."""

    specs: list[Any]
    dataset: Any  # LoadedDataset
    buffer_path: Path
    candidates_dir: Path
    ope: list[dict[str, Any]]
    behavior_value: float
    random_value: float | None
    action_bounds: Any
    info: dict[str, Any] = field(default_factory=dict)

    def ope_scores(self, key: str) -> list[float]:
        """Every candidate's OPE score ``key`` (an :data:`~o2o_select.rl.ope.RANKING_KEYS`
        name), in pool order."""
        from o2o_select.rl.ope import named_estimates

        return [named_estimates(o)[key] for o in self.ope]


#: Progress lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info


def resolve_dataset(cfg: OfflineConfig, run_dir: Path) -> Any:
    """Load ``cfg.dataset`` or make it (once) into ``run_dir/dataset.h5``."""
    from o2o_select.rl.datasets import KINDS, load_dataset, make_dataset, save_dataset

    p = Path(cfg.dataset)
    if cfg.dataset in KINDS and not p.exists():
        made = run_dir / DATASET_FILE
        if made.is_file():
            return load_dataset(made, cfg.env)
        sac = "" if cfg.dataset == "random" else f", behaviour SAC {cfg.sac_steps} steps"
        _log(f"[dataset] making {cfg.env} {cfg.dataset} ({cfg.dataset_size} transitions{sac})")
        ds = make_dataset(
            cfg.env,
            cfg.dataset,
            cfg.dataset_size,
            seed=cfg.seed,
            sac_steps=cfg.sac_steps,
            hidden=cfg.sac_hidden,
            progress=progress_enabled(),
        )
        save_dataset(ds, made)
        return load_dataset(made, cfg.env)
    if not p.exists():
        raise O2OError(f"dataset {cfg.dataset!r} is neither a file nor a kind ({', '.join(KINDS)})")
    return load_dataset(p, cfg.env)


def held_dataset(cfg: OfflineConfig, run_dir: Path) -> Any:
    """``D`` as the run folder holds it (``offline.d3buf``), or ``None`` where it holds none.

    A resume reads this, so the dataset file given to the first run may be gone:
    the dump is verified against its recorded sha256 and loaded with the
    provenance, format and source recorded beside it (``offline.d3buf.json``),
    so it is the dataset the run started from (:func:`_dump_buffer` then
    checks its fingerprint too).  ``None`` for a dataset the run made itself
    (``dataset.h5`` is read instead) and for run folders of older versions
    (no ``offline.d3buf.json``).

    Raises
    ------
    O2OError
        One line: the dump differs from its recorded sha256, or the record is
        malformed, or the dump is not a readable dataset.
    """
    from o2o_select.core.jsonutil import load_json_text
    from o2o_select.rl.datasets import KINDS, LoadedDataset, load_dataset
    from o2o_select.rl.datasets.load import _read_provenance
    from o2o_select.rl.datasets.model import PROVENANCE_ATTR

    buf, held = run_dir / BUFFER_FILE, run_dir / HELD_FILE
    if (cfg.dataset in KINDS and (run_dir / DATASET_FILE).is_file()) or not (
        buf.is_file() and held.is_file() and (run_dir / IDENTITY_FILE).is_file()
    ):
        return None
    check_sha256(buf, required=False)  # recorded since this file exists; refused if changed
    doc = load_json_text(read_input_bytes(held, "held-dataset record"), str(held))
    if (
        not isinstance(doc, dict)
        or not isinstance(doc.get("format"), str)
        or not isinstance(doc.get("path"), str | None)
    ):
        raise O2OError(f"{held}: not a held-dataset record (format, path, provenance)")
    prov = _read_provenance(str(held), {PROVENANCE_ATTR: json.dumps(doc.get("provenance", {}))})
    ds = load_dataset(buf, cfg.env)
    return LoadedDataset(
        ds.buffer,
        provenance=prov,
        path=None if doc["path"] is None else Path(doc["path"]),
        format=doc["format"],
    )


def _dataset_identity(cfg: OfflineConfig, ds: Any) -> dict[str, Any]:
    """What makes ``D`` this dataset: its source, settings if made, and a fingerprint."""
    from o2o_select.rl.datasets import KINDS
    from o2o_select.rl.pool import dataset_fingerprint

    ident: dict[str, Any] = {
        "env": cfg.env,
        "source": cfg.dataset,
        "fingerprint": dataset_fingerprint(ds.buffer),
    }
    if cfg.dataset in KINDS and not Path(cfg.dataset).exists():
        ident.update(
            dataset_size=cfg.dataset_size,
            sac_steps=cfg.sac_steps,
            sac_hidden=list(cfg.sac_hidden),
            seed=cfg.seed,
        )
    return json.loads(json.dumps(ident, default=str))


def candidate_specs(cfg: OfflineConfig, pool_file: str | Path | None = None) -> list[Any]:
    """The pool: a pool file, or the paper's grid (with the size overrides).

    ``pool_file``: read the pool from this file instead of ``cfg.pool`` (a run
    folder's own copy of it).
    """
    from o2o_select.rl.pool import default_grid, load_pool_file

    if cfg.pool is not None:
        if cfg.hidden_units is not None or cfg.batch_size is not None:
            raise O2OError(
                "--hidden/--batch-size apply to the default grid; put them in the pool file"
            )
        return load_pool_file(cfg.pool if pool_file is None else pool_file)
    overrides: dict[str, Any] = {}
    if cfg.hidden_units is not None:
        overrides["hidden_units"] = list(cfg.hidden_units)
    if cfg.batch_size is not None:
        overrides["batch_size"] = cfg.batch_size
    return default_grid(overrides=overrides)


def _pretrain_task(
    spec: dict[str, Any],
    buffer_path: str,
    n_steps: int,
    out_dir: str,
    seed: int,
    action_bounds: Any,
    device: str = "cpu:0",
) -> dict[str, Any]:
    from o2o_select.rl.pool import CandidateSpec, pretrain

    # A progress bar where this process's o2o_select logger shows INFO (a Ray worker
    # has its submitter's verbosity: rl.scale).

    res = pretrain(
        CandidateSpec.from_dict(spec),
        buffer_path,
        n_steps,
        out_dir,
        seed,
        progress=progress_enabled(),
        action_bounds=action_bounds,
        device=device,
    )
    return {"name": res.name, "skipped": res.skipped, "wall_s": res.meta.get("wall_s")}


def _ope_task(
    name: str,
    out_dir: str,
    buffer_path: str,
    n_steps: int,
    seed: int,
    fqe_hidden: list[int],
    device: str = "cpu:0",
) -> dict[str, Any]:
    from o2o_select.rl.ope import estimate_candidate_ope

    return estimate_candidate_ope(
        name, out_dir, buffer_path, n_steps, seed, fqe_hidden=tuple(fqe_hidden), device=device
    )


def cached_or_mapped(
    fn: Any,
    kwargs: list[dict[str, Any]],
    marks: list[Path],
    scale: ScaleConfig | None,
    label: str,
    costs: list[float] | None = None,
) -> list[Any]:
    """Run cached tasks in-process and dispatch only the rest.

    Tasks whose output file exists run in-process (a cheap cache check that
    still refuses mismatched settings); only the rest are dispatched, so a
    resumed run does not start Ray for nothing.
    """
    todo = [k for k, m in enumerate(marks) if not m.is_file()]
    out: list[Any] = [None] * len(kwargs)
    for k, m in enumerate(marks):
        if m.is_file():
            out[k] = fn(**kwargs[k])
    if todo:
        todo_costs = None if costs is None else [costs[k] for k in todo]
        for k, r in zip(
            todo,
            map_tasks(fn, [kwargs[k] for k in todo], scale, label, costs=todo_costs),
            strict=True,
        ):
            out[k] = r
    else:
        _log(f"[{label}] all {len(kwargs)} reused from the run folder")
    return out


def _action_bounds(env_id: str) -> Any:
    """The action bounds of ``env_id`` (an env made and closed for them)."""
    from o2o_select.rl.envs import make_env
    from o2o_select.rl.pool import env_action_bounds

    env = make_env(env_id)
    bounds = env_action_bounds(env)
    env.close()
    return bounds


def _dump_buffer(cfg: OfflineConfig, ds: Any, run_dir: Path) -> Path:
    """``D``'s d3rlpy dump in ``run_dir`` (made once, with its identity beside it).

    Raises
    ------
    O2OError
        If the run folder's dump was made from another dataset.
    """
    buf = run_dir / BUFFER_FILE
    ident = _dataset_identity(cfg, ds)
    ident_path = run_dir / IDENTITY_FILE
    if buf.is_file() and ident_path.is_file():
        stored = json.loads(ident_path.read_text())
        if stored != ident:
            diff = ", ".join(
                f"{k}: {stored.get(k)!r} there, {ident.get(k)!r} now"
                for k in sorted(set(stored) | set(ident))
                if stored.get(k) != ident.get(k)
            )
            raise O2OError(f"{run_dir}: was built from another dataset ({diff}); use a new folder")
    else:
        from o2o_select.core.jsonutil import numpy_default

        with atomic_output(buf, "w+b") as f:  # h5py needs a readable handle
            ds.buffer.dump(f)
        record_sha256(buf)
        held = {
            "format": ds.format,
            "path": None if ds.path is None else str(ds.path),
            "provenance": ds.provenance,
        }
        atomic_write_text(run_dir / HELD_FILE, json.dumps(held, indent=1, default=numpy_default))
        atomic_write_text(ident_path, json.dumps(ident, indent=1))  # last: the dump is complete
    return buf


def _pretrain_all(
    cfg: OfflineConfig,
    specs: list[Any],
    buf: Path,
    cdir: Path,
    bounds: Any,
    device: str,
    scale: ScaleConfig | None,
) -> None:
    """Pretrain every candidate not yet in ``cdir`` (candidate ``k`` from seed ``seed + k``)."""
    from o2o_select.experiments.costs import fit_seconds

    pre = [
        dict(
            spec=s.to_dict(),
            buffer_path=str(buf),
            n_steps=cfg.pretrain_steps,
            out_dir=str(cdir),
            seed=cfg.seed + k,
            action_bounds=bounds,
            device=device,
        )
        for k, s in enumerate(specs)
    ]
    cached_or_mapped(
        _pretrain_task,
        pre,
        [CheckpointLayout(cdir).candidate(s.name).policy(0) for s in specs],
        scale,
        "pretrain",
        costs=[fit_seconds(s, cfg.pretrain_steps, "offline") for s in specs],
    )


def _ope_all(
    cfg: OfflineConfig,
    specs: list[Any],
    buf: Path,
    cdir: Path,
    device: str,
    scale: ScaleConfig | None,
) -> list[Any]:
    """Every candidate's OPE estimates, in pool order (those in ``cdir`` reused)."""
    ope_kw = [
        dict(
            name=s.name,
            out_dir=str(cdir),
            buffer_path=str(buf),
            n_steps=cfg.ope_steps,
            seed=cfg.seed + k,
            fqe_hidden=list(cfg.fqe_hidden),
            device=device,
        )
        for k, s in enumerate(specs)
    ]
    return cached_or_mapped(
        _ope_task, ope_kw, [cdir / s.name / "ope.json" for s in specs], scale, "ope"
    )


def _write_summary(
    run_dir: Path, specs: list[Any], ope: list[Any], ds: Any, random_value: Any
) -> None:
    """Write ``offline.json``: every candidate's OPE estimates, ``v_B`` and the random value."""
    from o2o_select.rl.ope import named_estimates

    atomic_write_text(
        run_dir / "offline.json",
        json.dumps(
            {
                "ope": [
                    {"candidate": s.name, **named_estimates(o)}
                    for s, o in zip(specs, ope, strict=True)
                ],
                "behavior_value": ds.behavior_value,
                "random_value": random_value,
            },
            indent=1,
            default=str,
        ),
    )


def run_offline(
    cfg: OfflineConfig,
    run_dir: str | Path,
    scale: ScaleConfig | None = None,
    dataset: Any = None,
    pool_file: str | Path | None = None,
) -> OfflineResult:
    """Run (or resume) the offline stage in ``run_dir``.

    ``dataset``: ``cfg.dataset`` already loaded (and checked) by the caller;
    ``pool_file``: the pool file to read instead of ``cfg.pool``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    bounds = _action_bounds(cfg.env)
    if dataset is None:  # a resume: the dataset the run folder holds, else the source again
        dataset = held_dataset(cfg, run_dir)
    ds = dataset if dataset is not None else resolve_dataset(cfg, run_dir)
    buf = _dump_buffer(cfg, ds, run_dir)
    specs = candidate_specs(cfg, pool_file)
    cdir = run_dir / CANDIDATES
    device = (scale or ScaleConfig(workers=1)).resolved_device()
    _log(
        f"[offline] {len(specs)} candidates, {cfg.pretrain_steps} pretraining steps each; "
        f"D: {ds.n_episodes} episodes, {ds.n_transitions} transitions, "
        f"v_B = {ds.behavior_value:.2f}"
    )
    _pretrain_all(cfg, specs, buf, cdir, bounds, device, scale)
    ope = _ope_all(cfg, specs, buf, cdir, device, scale)
    random_value = ds.provenance.get("random_value")
    info = {"dataset": ds.info(), "config": asdict(cfg)}
    _write_summary(run_dir, specs, ope, ds, random_value)
    return OfflineResult(
        specs,
        ds,
        buf,
        cdir,
        ope,
        float(ds.behavior_value),
        None if random_value is None else float(random_value),
        bounds,
        info,
    )

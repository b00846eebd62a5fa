"""The stage tasks of ``o2o experiment``: datasets, pretraining, OPE, bank sweep, bank assembly.

Each task is a top-level function of picklable arguments (a Ray task), is
idempotent, and proves its output with a ``.done.json`` marker holding the
stage key and the sha256 of every output file.  A task whose marker matches
does nothing; a marker whose files no longer hash to what it recorded (a
truncated or edited file) is treated as absent, and the stage is rebuilt.

Layout under the experiment folder ``OUT``::

    datasets/<env>-s<seed>-<key>/   <kind>.hdf5, <kind>.d3buf, .done.json
    offline/<env>-<kind>-s<seed>-<key>/candidates/<name>/
                                    pretrained.d3, meta.json, ope.json, *.done.json
    banks/<env>-<kind>-s<seed>-<key>/
                                    records/<name>.json, ft/, bank.json.gz, .done.json
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_output
from o2o_select.logging import get_logger, progress_enabled

MARKER = ".done.json"
MARKER_FORMAT = "o2o-stage/1"


#: Progress lines: INFO records of this module's logger (o2o_select.logging); what a
#: quiet run still shows (a stage rebuilt, a bank left out) is a WARNING record.
_log = get_logger(__name__).info
_warn = get_logger(__name__).warning


# -- markers ------------------------------------------------------------------------------
class _Clock:
    """Wall and CPU seconds of this process since it was made (``process_time`` counts every
    thread of the process, torch's intra-op threads included, and not other processes)."""

    def __init__(self) -> None:
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()

    def info(self) -> dict[str, float]:
        """``{"wall_s", "cpu_s"}`` so far, rounded to milliseconds."""
        return {
            "wall_s": round(time.perf_counter() - self.wall0, 3),
            "cpu_s": round(time.process_time() - self.cpu0, 3),
        }


def _sha(path: Path) -> str:
    from o2o_select.rl.ope import file_sha256

    return file_sha256(path)


def marker_path(folder: Path, name: str = "") -> Path:
    """``folder/.done.json`` or ``folder/.<name>.done.json``."""
    return folder / (f".{name}{MARKER}" if name else MARKER)


def write_marker(
    folder: Path, key: str, files: list[str], info: dict[str, Any] | None = None, name: str = ""
) -> None:
    """Record that ``files`` (relative to ``folder``) are the stage output of ``key``."""
    from o2o_select.core.fsutil import atomic_write_text

    doc = {
        "format": MARKER_FORMAT,
        "key": key,
        "files": {f: _sha(folder / f) for f in files},
        "info": info or {},
    }
    atomic_write_text(marker_path(folder, name), json.dumps(doc, indent=1, sort_keys=True) + "\n")


def read_marker(folder: Path, key: str, name: str = "") -> dict[str, Any] | None:
    """The marker's ``info`` if it proves ``key``'s output is intact, else None.

    A marker of another key, or one whose files are missing or hash
    differently (truncated, edited), proves nothing: the stage reruns.
    """
    p = marker_path(folder, name)
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != MARKER_FORMAT or doc.get("key") != key:
        return None
    files = doc.get("files")
    if not isinstance(files, dict):
        return None
    for f, h in files.items():
        fp = folder / f
        if not fp.is_file() or _sha(fp) != h:
            _warn(f"[experiment] {fp}: does not match its recorded sha256; rebuilding the stage")
            return None
    info = doc.get("info")
    return info if isinstance(info, dict) else {}


def is_done(folder: Path, key: str, name: str = "") -> bool:
    """Whether the stage output of ``key`` in ``folder`` exists and is intact."""
    return read_marker(folder, key, name) is not None


# -- pairs --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pair:
    """One (env, dataset kind, seed) of the suite."""

    env: str
    kind: str
    seed: int

    @property
    def label(self) -> str:
        """``ENV-KIND-sSEED``: the bank's file name without ``.json.gz``."""
        return f"{self.env}-{self.kind}-s{self.seed}"


def env_kwargs(max_episode_steps: int | None) -> dict[str, Any]:
    """``gym.make`` keyword arguments of the experiment's time limit."""
    return {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}


# -- stage 1: datasets --------------------------------------------------------------------
def dataset_task(
    env: str,
    seed: int,
    kinds: list[str],
    settings: dict[str, Any],
    folder: str,
    key: str,
) -> dict[str, Any]:
    """Make every kind of ``(env, seed)`` from one behaviour-SAC run; D4RL HDF5 + d3rlpy dump.

    Returns the marker's info: per kind ``behavior_value``, ``random_value``,
    ``transitions`` and ``episodes``.
    """
    import warnings

    from o2o_select.rl.datasets import DatasetConfig, make_datasets, save_dataset

    out = Path(folder)
    done = read_marker(out, key)
    if done is not None:
        return done
    clock = _Clock()
    out.mkdir(parents=True, exist_ok=True)
    _log(
        f"[dataset] {env} seed {seed}: {', '.join(kinds)} from one behaviour SAC "
        f"({settings['sac_steps']} steps), {settings['n_transitions']} transitions each"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        recipe = DatasetConfig(**{**settings, "sac_hidden": tuple(settings["sac_hidden"])})
        made = make_datasets(
            env, kinds, seed=seed, progress=progress_enabled(), **recipe.make_kwargs()
        )
    warned = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    files: list[str] = []
    info: dict[str, Any] = {"warnings": warned, "kinds": {}}
    for kind, ds in made.items():
        save_dataset(ds, out / f"{kind}.hdf5", overwrite=True)
        with atomic_output(out / f"{kind}.d3buf", "w+b") as f:  # h5py needs a readable handle
            ds.buffer.dump(f)
        files += [f"{kind}.hdf5", f"{kind}.d3buf"]
        sac = ds.provenance.get("sac", {})
        info["kinds"][kind] = {
            "behavior_value": float(ds.behavior_value),
            "random_value": float(ds.provenance["random_value"]),
            "transitions": int(ds.n_transitions),
            "episodes": int(ds.n_episodes),
            "return_stats": ds.return_stats(),
            "sac_medium": sac.get("medium_snapshot"),
            "sac_expert": sac.get("expert_snapshot"),
        }
    info.update(clock.info())
    write_marker(out, key, files, info)
    for w in warned:
        _warn(f"[dataset] warning: {w}")
    return info


# -- stage 2, 3: pretraining and OPE --------------------------------------------------------
def pretrain_task(
    spec: dict[str, Any],
    buffer_path: str,
    n_steps: int,
    candidates: str,
    seed: int,
    action_bounds: Any,
    key: str,
    device: str = "cpu:0",
) -> dict[str, Any]:
    """Pretrain one candidate (``candidates/<name>/pretrained.d3``), marked by ``key``."""
    from o2o_select.rl.pool import META, PRETRAINED, CandidateSpec, pretrain

    folder = Path(candidates) / str(spec["name"])
    done = read_marker(folder, key, "pretrain")
    if done is not None:
        return done
    clock = _Clock()
    # A checkpoint without a valid marker is of unknown integrity: retrain it.
    for f in (PRETRAINED, META, "ope.json"):
        (folder / f).unlink(missing_ok=True)
    pretrain(
        CandidateSpec.from_dict(spec),
        buffer_path,
        n_steps,
        candidates,
        seed,
        action_bounds=action_bounds,
        device=device,
    )
    info = {**clock.info(), "grad_steps": n_steps}
    write_marker(folder, key, [PRETRAINED, META], info, "pretrain")
    return info


def ope_task(
    name: str,
    buffer_path: str,
    n_steps: int,
    candidates: str,
    seed: int,
    fqe_hidden: list[int],
    key: str,
    device: str = "cpu:0",
) -> dict[str, Any]:
    """FQE and critic estimates of one pretrained candidate (``ope.json``), marked by ``key``."""
    from o2o_select.rl.ope import estimate_candidate_ope

    folder = Path(candidates) / name
    done = read_marker(folder, key, "ope")
    if done is not None:
        return done
    clock = _Clock()
    (folder / "ope.json").unlink(missing_ok=True)
    est = estimate_candidate_ope(
        name, candidates, buffer_path, n_steps, seed, fqe_hidden=tuple(fqe_hidden), device=device
    )
    info = {
        "fqe": float(est["fqe"]),
        "critic": float(est["critic"]),
        "grad_steps": n_steps,
        **clock.info(),
    }
    write_marker(folder, key, ["ope.json"], info, "ope")
    return info


# -- stage 4: the online sweep, one task per candidate ----------------------------------------
def dataset_info(folder: str | Path, kind: str) -> dict[str, Any]:
    """What the dataset stage recorded of ``kind`` (``behavior_value``, ``random_value``, ...)."""
    p = marker_path(Path(folder))
    try:
        return dict(json.loads(p.read_text())["info"]["kinds"][kind])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise O2OError(
            f"{p}: no dataset record for {kind!r} ({e}); the dataset stage did not finish"
        ) from None


def sweep_task(
    spec: dict[str, Any],
    candidates: str,
    bank_folder: str,
    buffer_path: str,
    env: str,
    kind: str,
    seed: int,
    bank: dict[str, Any],
    dataset_folder: str,
    max_episode_steps: int | None,
    key: str,
) -> dict[str, Any]:
    """Fine-tune one candidate J times and evaluate every checkpoint (resumable per checkpoint).

    ``v_B`` comes from the dataset stage's record.  The sweep does not depend on
    OPE (every candidate is fine-tuned and evaluated): the bank takes its OPE
    estimates at assembly, so a new OPE never repeats a sweep.
    """
    from o2o_select.experiments.bankbuild import build_candidate

    name = str(spec["name"])
    folder = Path(bank_folder)
    done = read_marker(folder / "records", key, name)
    if done is not None:
        return done
    clock = _Clock()
    behavior_value = dataset_info(dataset_folder, kind)["behavior_value"]
    build_candidate(
        spec,
        candidates,
        str(folder / "records"),
        buffer_path,
        env,
        seed,
        bank["iterations"],
        bank["eval_episodes"],
        bank["finetune_steps"],
        bank["explore_std"],
        # The arena's OPE score ranks nothing in a sweep (no strategy runs): v_B, a
        # value every candidate shares, keeps the sweep independent of OPE.
        behavior_value,
        behavior_value,
        env_kwargs=env_kwargs(max_episode_steps),
    )
    # A resumed sweep's seconds are those of the attempt that finished it.
    info = {"grad_steps": bank["iterations"] * bank["finetune_steps"], **clock.info()}
    write_marker(folder / "records", key, [f"{name}.json"], info, name)
    return info


# -- stage 5: assembly ------------------------------------------------------------------------
def assemble_task(
    pair: dict[str, Any],
    specs: list[dict[str, Any]],
    candidates: str,
    bank_folder: str,
    buffer_path: str,
    dataset_folder: str,
    provenance: dict[str, Any],
    bank: dict[str, Any],
    ope_key: str,
    key: str,
) -> dict[str, Any]:
    """Write the pair's curve bank (``bank.json.gz``) from the sweep records, with probes."""
    from o2o_select.core.bank import CurveBank, write_bank
    from o2o_select.experiments.bankbuild import bank_candidate, read_record, record_probes
    from o2o_select.rl.pool import CandidateSpec

    folder = Path(bank_folder)
    done = read_marker(folder, key)
    if done is not None:
        return done
    clock = _Clock()
    dinfo = dataset_info(dataset_folder, pair["kind"])
    cands = []
    opes = []
    for s in specs:
        spec = CandidateSpec.from_dict(s)
        rec = read_record(folder / "records" / f"{spec.name}.json")
        ope = json.loads((Path(candidates) / spec.name / "ope.json").read_text())
        opes.append(ope)
        cands.append(bank_candidate(spec, rec, ope, ope_key, bank["iterations"] + 1))
    states = record_probes(cands, candidates, buffer_path, bank["probe_states"], pair["seed"])
    from o2o_select.rl.ope import confidence_report

    conf = confidence_report([c.name for c in cands], opes, ope_key, seed=int(pair["seed"]))
    extra: dict[str, Any] = {
        "provenance": dict(
            provenance, dataset=dinfo, ope_confidence=None if conf is None else conf.to_dict()
        ),
        "probe_states": states,
    }
    cb = CurveBank(
        env=pair["env"],
        dataset=pair["kind"],
        seed=int(pair["seed"]),
        finetune_steps=bank["finetune_steps"],
        eval_steps=bank["eval_steps"] or bank["finetune_steps"],
        behavior_value=float(dinfo["behavior_value"]),
        random_value=float(dinfo["random_value"]),
        candidates=cands,
        extra=extra,
    )
    write_bank(cb, folder / "bank.json.gz")
    values = cb.values()
    info = {"v0_best": float(values[:, 0].max()), "oracle": float(values.max()), **clock.info()}
    write_marker(folder, key, ["bank.json.gz"], info)
    return info

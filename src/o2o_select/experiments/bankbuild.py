"""Build a curve bank from live runs: every candidate, every checkpoint, full episodes.

After the offline stage (:func:`o2o_select.experiments.offline.run_offline`,
same run folder, so a bank can reuse a run's pretrained pool), each candidate
is fine-tuned for ``J`` iterations of ``finetune_steps`` transitions and every
checkpoint ``j = 0 .. J`` is evaluated for ``M`` full greedy episodes.  One
task per candidate runs through :func:`o2o_select.rl.scale.map_tasks`.

Resume.  A task writes ``RUN_DIR/bank/<name>.json`` after every checkpoint; a
candidate with ``J + 1`` recorded checkpoints is never touched again, a partial
one continues from its last record.  Fine-tuning checkpoints live in
``RUN_DIR/bank/ft/<name>/`` (a copy of the pretrained policy plus ``ft_j``),
apart from the candidate folders that live selection runs fine-tune in.

Seeding.  Candidate ``name`` is fine-tuned by a one-candidate
:class:`~o2o_select.rl.live.LiveArena` seeded with ``(seed, "bank", name)``;
checkpoint ``j`` is evaluated from ``(seed, "bank-eval", name, j)``.  Results
depend on neither pool order, worker count nor resuming.
"""

from __future__ import annotations

import json
import math
import platform
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from o2o_select.core.arena import PAPER_FINETUNE_STEPS
from o2o_select.core.bank import BankCandidate, BankCheckpoint, CurveBank, Episodes, write_bank
from o2o_select.core.bank.validate import MAX_PROBE_STATES
from o2o_select.core.checks import check_positive_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import (
    atomic_copy,
    atomic_write_text,
    copy_checked,
    record_sha256,
    sha256_sidecar,
)
from o2o_select.experiments.offline import OfflineConfig, OfflineResult, run_offline
from o2o_select.logging import get_logger
from o2o_select.rl import EXPLORE_STD
from o2o_select.rl.ope import file_sha256
from o2o_select.rl.scale import ScaleConfig, map_tasks

#: Folder layout inside a run folder.
BANK_DIR = "bank"
FT_DIR = "ft"
RECORD_FORMAT = "o2o-bank-candidate/1"

#: Cap on evaluation transitions per episode for envs without a time limit.
_NO_LIMIT_CAP = 100_000


@dataclass(frozen=True)
class BankConfig:
    """``[bank]``: the online sweep that makes a curve bank, in ``o2o bank build`` and
    ``o2o experiment`` alike.

    Every candidate is fine-tuned ``iterations`` (J) times for ``finetune_steps``
    transitions; each checkpoint ``j = 0..J`` is evaluated for ``eval_episodes``
    (M) full greedy episodes.  ``eval_steps`` is only written to the bank, as the
    nominal cost a replay charges per evaluation (``None``: ``finetune_steps``).
    ``explore_std`` is the Gaussian exploration noise of candidates whose
    ``sample_action`` is deterministic.  ``probe_states`` dataset states are
    sampled once per bank and every candidate's greedy actions on them recorded
    (``probe_states`` / ``probe_actions``, for A-OPS kernels).

    The defaults are decided here, once, for both commands: ``J = 32`` is the
    paper's 320K budget over 10K-transition fine-tuning iterations
    (:data:`~o2o_select.core.arena.PAPER_FINETUNE_STEPS`), so a bank covers its
    largest budget; ``M = 10`` is what one of the paper's evaluations spends (10K
    transitions of 1000-step episodes), the replayed evaluation's own size; the
    paper's reported values average 100 rollouts, which ``configs/paper.toml``
    sets.  ``o2o bank build`` required ``iterations`` and ``eval_episodes``
    before these defaults were shared; the experiment's stage keys hash only
    settings that differ from these defaults, so changing one means bumping
    the sweep's key tag (``experiments/expconfig.py``).
    """

    iterations: int = 32
    eval_episodes: int = 10
    finetune_steps: int = PAPER_FINETUNE_STEPS
    eval_steps: int | None = None
    explore_std: float = EXPLORE_STD
    probe_states: int = 256

    def __post_init__(self) -> None:
        for name in ("iterations", "eval_episodes", "finetune_steps", "probe_states"):
            check_positive_int(getattr(self, name), name)
        if self.eval_steps is not None:
            check_positive_int(self.eval_steps, "eval_steps")
        v = self.explore_std
        if not (
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
        ):
            raise O2OError(f"explore_std: must be a finite number >= 0, got {v!r}")
        if self.probe_states > MAX_PROBE_STATES:
            raise O2OError(
                f"probe_states: at most {MAX_PROBE_STATES} (curve-bank format), "
                f"got {self.probe_states}"
            )

    @property
    def nominal_eval_steps(self) -> int:
        """``eval_steps`` with its default applied."""
        return self.finetune_steps if self.eval_steps is None else self.eval_steps


@dataclass(frozen=True)
class BankBuildConfig:
    """Settings of ``o2o bank build``: the offline stage's (``[offline]``) and the
    online sweep's (``[bank]``, the same :class:`BankConfig` as ``o2o experiment``'s)."""

    offline: OfflineConfig
    bank: BankConfig = field(default_factory=BankConfig)

    @staticmethod
    def from_dict(raw: Any, where: str = "config") -> BankBuildConfig:
        """A bank build from tables ``[offline]`` (:class:`OfflineConfig`) and ``[bank]``.

        Raises
        ------
        O2OError
            One line naming ``where``, the table and the key at fault.
        """
        from o2o_select.core.configio import ConfigError, from_table

        if not isinstance(raw, dict):
            raise ConfigError(f"{where}: not a bank-build config")
        unknown = sorted(set(raw) - {"offline", "bank"})
        if unknown:
            raise ConfigError(f"{where}: unknown table {unknown[0]!r}; known: offline, bank")
        try:
            off = from_table(OfflineConfig, raw.get("offline", {}), "offline")
            bank = from_table(BankConfig, raw.get("bank", {}), "bank")
        except O2OError as e:
            raise type(e)(f"{where}: {e}") from None
        return BankBuildConfig(off, bank)

    def to_tables(self) -> dict[str, Any]:
        """The ``[offline]`` and ``[bank]`` tables :meth:`from_dict` reads."""
        return {"offline": asdict(self.offline), "bank": asdict(self.bank)}


#: Progress lines: INFO records of this module's logger (o2o_select.logging); what a
#: quiet run still shows (a stage rebuilt, a bank left out) is a WARNING record.
_log = get_logger(__name__).info
_warn = get_logger(__name__).warning


# -- per-candidate task --------------------------------------------------------------
def _read_record(path: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The candidate's record, or None; refuse one made with other settings."""
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise O2OError(
            f"{path}: unreadable bank record ({e}); delete it to rebuild the candidate"
        ) from None
    if (
        not isinstance(rec, dict)
        or rec.get("format") != RECORD_FORMAT
        or not isinstance(rec.get("checkpoints"), list)
    ):
        raise O2OError(f"{path}: not a {RECORD_FORMAT} record; delete it to rebuild the candidate")
    old = rec.get("settings", {})
    for k, v in settings.items():
        if old.get(k) != v:
            raise O2OError(
                f"{path}: recorded {k}={old.get(k)!r}, asked {v!r}; "
                "delete the record or use another run folder"
            )
    return rec


def _install_pretrained(src: Path, dst: Path) -> None:
    """Copy ``pretrained.d3`` and ``meta.json`` into the bank's fine-tuning folder."""
    from o2o_select.rl.pool import META, PRETRAINED

    dst.mkdir(parents=True, exist_ok=True)
    for fname in (PRETRAINED, META):
        s, d = src / fname, dst / fname
        if not s.is_file():
            if fname == META:
                continue  # a pretrained .d3 made elsewhere may come without meta.json
            raise O2OError(f"{s}: no pretrained checkpoint; the offline stage did not finish")
        if (
            d.is_file()
            and d.stat().st_size == s.stat().st_size
            and file_sha256(d) == file_sha256(s)
        ):
            if fname == PRETRAINED and not sha256_sidecar(d).is_file():
                record_sha256(d)
            continue
        if fname == PRETRAINED:  # the stage marker proved the source; older ones have no sidecar
            copy_checked(s, d, required=False)
        else:
            atomic_copy(s, d)


def _episodes_block(returns: list[float], lengths: list[int]) -> dict[str, Any]:
    return {"returns": [float(r) for r in returns], "lengths": [int(n) for n in lengths]}


def build_candidate(
    spec: dict[str, Any],
    candidates_dir: str,
    bank_dir: str,
    buffer_path: str,
    env_id: str,
    seed: int,
    iterations: int,
    eval_episodes: int,
    finetune_steps: int,
    explore_std: float,
    ope: float,
    behavior_value: float,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Fine-tune one candidate ``iterations`` times, evaluating every checkpoint (resumable).

    A top-level function of picklable arguments (a :func:`map_tasks` task).
    ``env_kwargs`` go to ``gym.make`` for the fine-tuning and evaluation envs
    (e.g. ``max_episode_steps``).

    Returns
    -------
    dict
        The candidate's record: ``name``, ``settings`` and ``checkpoints``
        (``iterations + 1`` entries of ``returns``, ``lengths`` and, for
        ``j >= 1``, ``train``).

    Raises
    ------
    O2OError
        If the record was made with other settings, its fine-tuning checkpoints
        are missing, or an evaluation completes no episode.
    """
    from o2o_select.rl.pool import PRETRAINED

    name = str(spec["name"])
    src = Path(candidates_dir) / name
    pre = src / PRETRAINED
    if not pre.is_file():
        raise O2OError(f"{pre}: no pretrained checkpoint; the offline stage did not finish")
    bdir = Path(bank_dir)
    rec_path = bdir / f"{name}.json"
    settings = _candidate_settings(spec, pre, env_id, seed, finetune_steps, eval_episodes,
                                   explore_std, env_kwargs)  # fmt: skip
    need = iterations + 1
    rec = _read_record(rec_path, settings)
    if rec is not None and len(rec["checkpoints"]) >= need:
        _log(f"[bank] {name}: {need} checkpoints already recorded")
        return dict(rec, checkpoints=rec["checkpoints"][:need])
    ftdir = bdir / FT_DIR
    unverified = _unverified_checkpoints(ftdir / name) if rec is not None else []
    if unverified:
        # A stage's output that cannot be proved is rebuilt, never trusted or refused.
        _warn(
            f"[bank] {name}: {len(unverified)} fine-tuning checkpoint(s) carry no recorded "
            f"sha256 (written by an older o2o-select, or edited; first {unverified[0]}): "
            "rebuilding the candidate"
        )
        rec = None
    if rec is None:
        rec = _new_record(ftdir / name, name, settings)
    _install_pretrained(src, ftdir / name)
    arena, ledger = _candidate_arena(spec, buffer_path, env_id, ftdir, seed, iterations,
                                     finetune_steps, ope, behavior_value, explore_std,
                                     env_kwargs)  # fmt: skip
    eval_env, max_steps = _eval_env(env_id, env_kwargs, eval_episodes)
    try:
        done = len(rec["checkpoints"])
        latest = _check_resumable(arena, done, rec_path, ftdir / name)
        for j in range(done, need):
            t0 = time.perf_counter()
            if j >= 1:
                _reach_checkpoint(arena, ledger, j, latest, finetune_steps)
            ckpt, res = _evaluate_checkpoint(arena, eval_env, j, name, env_id, seed, eval_episodes,
                                             max_steps)  # fmt: skip
            rec["checkpoints"].append(ckpt)
            atomic_write_text(rec_path, json.dumps(rec, indent=1) + "\n")
            _log_checkpoint(name, j, iterations, res, time.perf_counter() - t0)
    finally:
        arena.close()
        eval_env.close()
    return rec


def _eval_env(
    env_id: str, env_kwargs: dict[str, Any] | None, eval_episodes: int
) -> tuple[Any, int | None]:
    """``(env, max_steps)``: the evaluation env, and a step cap where it has no time limit."""
    from o2o_select.rl.envs import make_env

    eval_env = make_env(env_id, **(env_kwargs or {}))
    limit = getattr(eval_env.spec, "max_episode_steps", None)
    return eval_env, None if limit else eval_episodes * _NO_LIMIT_CAP


def _log_checkpoint(name: str, j: int, iterations: int, res: Any, seconds: float) -> None:
    """The progress line of candidate ``name``'s checkpoint ``j``: its mean return and time."""
    _log(
        f"[bank] {name}: checkpoint {j}/{iterations}: mean return {res.estimate:.2f} "
        f"({res.n_episodes} episodes, {seconds:.1f} s)"
    )


def _candidate_arena(
    spec: dict[str, Any],
    buffer_path: str,
    env_id: str,
    ftdir: Path,
    seed: int,
    iterations: int,
    finetune_steps: int,
    ope: float,
    behavior_value: float,
    explore_std: float,
    env_kwargs: dict[str, Any] | None,
) -> tuple[Any, Any]:
    """``(arena, ledger)`` of one candidate, for ``iterations`` fine-tunings.

    The arena is a one-candidate :class:`~o2o_select.rl.live.LiveArena`.
    """
    from o2o_select.core.ledger import BudgetLedger
    from o2o_select.rl.live import LiveArena, derive_seed
    from o2o_select.rl.pool import CandidateSpec

    ledger = BudgetLedger(limit=iterations * finetune_steps)
    arena = LiveArena(
        [CandidateSpec.from_dict(spec)],
        buffer_path,
        env_id,
        ftdir,
        finetune_steps=finetune_steps,
        eval_steps=finetune_steps,
        ledger=ledger,
        seed=derive_seed(seed, "bank", str(spec["name"])),
        ope=[float(ope)],
        behavior_value=float(behavior_value),
        explore_std=explore_std,
        max_loaded=1,
        env_kwargs=env_kwargs,
    )
    return arena, ledger


def _candidate_settings(
    spec: dict[str, Any],
    pre: Path,
    env_id: str,
    seed: int,
    finetune_steps: int,
    eval_episodes: int,
    explore_std: float,
    env_kwargs: dict[str, Any] | None,
) -> dict[str, Any]:
    """What a candidate's record must match to be resumed.

    The pretrained file's sha256 is included.
    """
    settings = {
        "env": env_id,
        "seed": int(seed),
        "spec": spec,
        "finetune_steps": int(finetune_steps),
        "eval_episodes": int(eval_episodes),
        "explore_std": float(explore_std),
        "pretrained_sha256": file_sha256(pre),
    }
    if env_kwargs:
        settings["env_kwargs"] = dict(env_kwargs)
    return settings


def _unverified_checkpoints(folder: Path) -> list[Path]:
    """The fine-tuned policy files of ``folder`` without a recorded sha256 (unloadable)."""
    from o2o_select.rl.pool.layout import CandidateFiles

    files, out, j = CandidateFiles(folder), [], 1
    while files.policy(j).is_file():
        if not sha256_sidecar(files.policy(j)).is_file():
            out.append(files.policy(j))
        j += 1
    return out


def _new_record(folder: Path, name: str, settings: dict[str, Any]) -> dict[str, Any]:
    """An empty record; whatever fine-tuning is in ``folder`` is of unknown settings: removed."""
    shutil.rmtree(folder, ignore_errors=True)
    return {"format": RECORD_FORMAT, "candidate": name, "settings": settings, "checkpoints": []}


def _check_resumable(arena: Any, done: int, rec_path: Path, folder: Path) -> int:
    """The latest fine-tuning checkpoint on disk, refusing a record that is ahead of it."""
    latest = int(arena.latest_checkpoint(0))
    if done >= 1 and latest < done - 1:
        raise O2OError(
            f"{rec_path}: records checkpoints 0..{done - 1} but fine-tuning "
            f"checkpoint {done - 1} is missing in {folder}; "
            "delete the record to rebuild the candidate"
        )
    return latest


def _reach_checkpoint(arena: Any, ledger: Any, j: int, latest: int, finetune_steps: int) -> None:
    """Put the arena's candidate at checkpoint ``j >= 1``.

    It is restored if on disk, else fine-tuned once.
    """
    if latest >= j:  # fine-tuned before an interruption, not yet evaluated
        arena.restore(0, j)
    else:
        if arena.checkpoint(0) != j - 1:
            arena.restore(0, j - 1)
        ledger.spent = (j - 1) * finetune_steps  # the ledger tracks the checkpoint
        arena.finetune(0)


def _evaluate_checkpoint(
    arena: Any,
    eval_env: Any,
    j: int,
    name: str,
    env_id: str,
    seed: int,
    eval_episodes: int,
    max_steps: int | None,
) -> tuple[dict[str, Any], Any]:
    """Checkpoint ``j``'s record block (its ``train`` block for ``j >= 1``) and the evaluation.

    Raises
    ------
    O2OError
        If fewer than ``eval_episodes`` episodes finish.
    """
    from o2o_select.rl.evaluate import evaluate_episodes
    from o2o_select.rl.live import derive_seed

    res = evaluate_episodes(arena.algo(0), eval_env, eval_episodes,
                            derive_seed(seed, "bank-eval", name, j), max_steps)  # fmt: skip
    if res.n_episodes < eval_episodes:
        raise O2OError(
            f"{env_id}: candidate {name!r} checkpoint {j}: only {res.n_episodes} "
            f"of {eval_episodes} evaluation episodes finished in {res.steps} steps"
        )
    ckpt = _episodes_block(res.returns, res.lengths)
    if j >= 1:
        tr = arena.train_episodes(0, j)
        ckpt["train"] = _episodes_block(tr["returns"], tr["lengths"])
    return ckpt, res


# -- bank assembly -----------------------------------------------------------------------
def random_policy_value(env_id: str, n_episodes: int, seed: int) -> float:
    """Mean return of ``n_episodes`` full episodes of the uniform-random policy."""
    from o2o_select.rl.envs import make_env

    env = make_env(env_id)
    limit = getattr(env.spec, "max_episode_steps", None)
    cap = None if limit else n_episodes * _NO_LIMIT_CAP
    try:
        env.reset(seed=int(seed))
        env.action_space.seed(int(seed))
        returns: list[float] = []
        ret, steps = 0.0, 0
        while len(returns) < n_episodes and (cap is None or steps < cap):
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret += float(r)
            steps += 1
            if term or trunc:
                returns.append(ret)
                ret = 0.0
                env.reset()
    finally:
        env.close()
    if not returns:
        raise O2OError(f"{env_id}: the random policy finished no episode in {steps} steps")
    return float(sum(returns) / len(returns))


def dataset_name(cfg: OfflineConfig, provenance: dict[str, Any]) -> str:
    """The bank's ``dataset``: the kind asked for, the file's provenance kind, or its stem."""
    from o2o_select.rl.datasets import KINDS

    p = Path(cfg.dataset)
    if cfg.dataset in KINDS and not p.exists():
        return cfg.dataset
    kind = provenance.get("kind")
    if isinstance(kind, str) and kind:
        return kind
    name = p.name
    for suffix in (".gz", ".hdf5", ".h5", ".d3buf"):
        name = name.removesuffix(suffix)
    return name or str(p)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("o2o-select", "d3rlpy", "torch", "gymnasium", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def read_record(path: Path) -> dict[str, Any]:
    """A finished candidate record written by :func:`build_candidate`."""
    rec = _read_record(path, {})
    if rec is None:
        raise O2OError(f"{path}: no bank record; the sweep did not finish")
    return rec


def bank_candidate(
    spec: Any,
    rec: dict[str, Any],
    ope: dict[str, Any],
    ope_key: str,
    n_checkpoints: int | None = None,
) -> BankCandidate:
    """The bank entry of one candidate from its sweep record and OPE estimates.

    Every named estimate (:func:`o2o_select.rl.ope.named_estimates`) goes into the
    bank's ``estimates``; ``ope_key`` names the one that ranks (the bank's ``ope``).
    """
    from o2o_select.rl.ope import named_estimates
    from o2o_select.rl.pool import hparams

    named = named_estimates(ope)
    if ope_key not in named:
        raise O2OError(f"candidate {spec.name!r}: its OPE result has no {ope_key!r} estimate")

    ckpts = []
    points = rec["checkpoints"] if n_checkpoints is None else rec["checkpoints"][:n_checkpoints]
    if n_checkpoints is not None and len(points) < n_checkpoints:
        raise O2OError(
            f"candidate {spec.name!r}: record has {len(points)} checkpoints, need {n_checkpoints}"
        )
    for p in points:
        tr = p.get("train")
        ckpts.append(
            BankCheckpoint(
                eval=Episodes(p["returns"], p["lengths"]),
                train=None if tr is None else Episodes(tr["returns"], tr["lengths"]),
            )
        )
    return BankCandidate(
        name=spec.name,
        algo=spec.algo,
        hparams=hparams(spec),
        ope=named[ope_key],
        checkpoints=ckpts,
        extra={
            "fqe": named["fqe"],
            "critic": named["critic"],
            "estimates": named,
            "overrides": spec.overrides,
        },
    )


def record_probes(
    candidates: list[BankCandidate],
    candidates_dir: str | Path,
    buffer_path: str | Path,
    n: int,
    seed: int,
) -> list[list[float]]:
    """Sample ``n`` dataset states (seeded by ``seed``) and record every candidate's
    greedy actions on them as its ``extra["probe_actions"]``.

    Returns
    -------
    list of list of float
        The states: the bank's ``probe_states`` (``[bank] probe_states`` of them).
    """
    from o2o_select.rl.pool import PRETRAINED
    from o2o_select.rl.probes import probe_actions, probe_sample

    states = probe_sample(buffer_path, n, seed)
    for c in candidates:
        c.extra["probe_actions"] = probe_actions(Path(candidates_dir) / c.name / PRETRAINED, states)
    return states


def _sweep_records(
    cfg: BankBuildConfig,
    off: OfflineResult,
    bdir: Path,
    scale: ScaleConfig | None,
) -> list[dict[str, Any]]:
    """Every candidate's record (:func:`build_candidate`), one task per candidate."""
    from o2o_select.rl.ope import named_estimates

    oc = cfg.offline
    return map_tasks(
        build_candidate,
        [
            dict(
                spec=s.to_dict(),
                candidates_dir=str(off.candidates_dir),
                bank_dir=str(bdir),
                buffer_path=str(off.buffer_path),
                env_id=oc.env,
                seed=oc.seed,
                iterations=cfg.bank.iterations,
                eval_episodes=cfg.bank.eval_episodes,
                finetune_steps=cfg.bank.finetune_steps,
                explore_std=cfg.bank.explore_std,
                ope=float(named_estimates(o)[oc.ope_key]),
                behavior_value=off.behavior_value,
            )
            for s, o in zip(off.specs, off.ope, strict=True)
        ],
        scale,
        label="bank",
    )


def _random_value(cfg: BankBuildConfig, off: OfflineResult) -> tuple[float, str]:
    """``(value, source)`` of the random policy: the dataset's, or measured when it has none."""
    if off.random_value is not None:
        return off.random_value, "dataset"
    from o2o_select.rl.live import derive_seed

    oc = cfg.offline
    random_value = random_policy_value(
        oc.env, cfg.bank.eval_episodes, derive_seed(oc.seed, "bank-random")
    )
    return random_value, f"measured ({cfg.bank.eval_episodes} episodes)"


def _provenance(cfg: BankBuildConfig, ds: Any, rv_source: str) -> dict[str, Any]:
    """The bank's ``provenance``: the settings, dataset and package versions it was built with."""
    oc = cfg.offline
    return {
        "tool": "o2o bank build",
        "pool": oc.pool if oc.pool is not None else "default-grid",
        "iterations": cfg.bank.iterations,
        "eval_episodes": cfg.bank.eval_episodes,
        "explore_std": cfg.bank.explore_std,
        "random_value_source": rv_source,
        "dataset_source": oc.dataset,
        "dataset_transitions": ds.n_transitions,
        "dataset_episodes": ds.n_episodes,
        "offline": asdict(oc),
        "versions": _versions(),
    }


def _log_bank(bank: CurveBank, out: Path) -> None:
    """Each candidate's first, last and best value, and where the bank went."""
    for c in bank.candidates:
        v = [p.value for p in c.checkpoints]
        _log(f"[bank] {c.name}: v_0 {v[0]:.2f}, v_{len(v) - 1} {v[-1]:.2f}, best {max(v):.2f}")
    _log(f"[bank] wrote {out}")


def build_bank(
    cfg: BankBuildConfig,
    out: str | Path,
    run_dir: str | Path,
    scale: ScaleConfig | None = None,
) -> CurveBank:
    """Run (or resume) the offline stage and the online sweep; write the bank to ``out``.

    Raises
    ------
    O2OError
        On any user error of the offline stage or the sweep (see
        :func:`build_candidate`); the bank is written only when complete.
    """
    out = Path(out)
    if not out.parent.is_dir():
        raise O2OError(f"{out}: folder {out.parent} does not exist")
    run_dir = Path(run_dir)
    from o2o_select.experiments.live_run import lock_run_dir

    run_dir.mkdir(parents=True, exist_ok=True)
    lock_run_dir(run_dir)  # the folder `o2o run` shares: one process at a time
    off: OfflineResult = run_offline(cfg.offline, run_dir, scale)
    bdir = run_dir / BANK_DIR
    bdir.mkdir(parents=True, exist_ok=True)
    oc = cfg.offline
    b = cfg.bank
    _log(
        f"[bank] {len(off.specs)} candidates x {b.iterations} iterations of "
        f"{b.finetune_steps} steps, {b.eval_episodes} evaluation episodes per checkpoint"
    )
    records = _sweep_records(cfg, off, bdir, scale)
    random_value, rv_source = _random_value(cfg, off)
    ds = off.dataset
    provenance = _provenance(cfg, ds, rv_source)
    cands = [
        bank_candidate(s, r, o, oc.ope_key)
        for s, r, o in zip(off.specs, records, off.ope, strict=True)
    ]
    states = record_probes(
        cands, off.candidates_dir, off.buffer_path, cfg.bank.probe_states, oc.seed
    )
    bank = CurveBank(
        env=oc.env,
        dataset=dataset_name(oc, ds.provenance),
        seed=oc.seed,
        finetune_steps=cfg.bank.finetune_steps,
        eval_steps=cfg.bank.nominal_eval_steps,
        behavior_value=float(off.behavior_value),
        random_value=float(random_value),
        candidates=cands,
        extra={"provenance": provenance, "probe_states": states},
    )
    write_bank(bank, out)
    _log_bank(bank, out)
    return bank

"""``o2o run``: the whole paper, live, in one resumable run folder.

Layout of a run folder::

    config.json             the RunConfig (checked on --resume)
    dataset.h5, offline.d3buf, offline.json, candidates/<name>/   offline stage
    online/<strategy>/candidates/<name>/ft_j.*                    fine-tuned states
    online/<strategy>/journal.jsonl                               every charge and outcome
    online/<strategy>/result.json, policy.d3                      per strategy
    policy.d3, report.json, summary.md, figures/*.png             the main strategy

The online stage of each strategy starts from its own copy of the pretrained
candidates, so strategies never see each other's fine-tuning.  Its journal is
written as events happen; ``--resume`` replays it (see
:mod:`o2o_select.core.journal`), so a run killed at any point -- even by
SIGKILL mid-iteration -- continues with the budget already spent still spent.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import socket
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.checks import check_depth
from o2o_select.core.errors import ForecastFallbackWarning, O2OError
from o2o_select.core.fsutil import (
    atomic_copy,
    atomic_path,
    atomic_write_text,
    copy_checked,
    read_input_bytes,
)
from o2o_select.core.journal import Journal
from o2o_select.core.jsonutil import dumps_strict, json_default, load_json_text
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import (
    STRATEGIES,
    Action,
    Evaluate,
    FineTune,
    HistoryStep,
    OursStep,
    Outcome,
    SelectionResult,
    deployments,
    make_strategy,
    run_strategy,
    step_to_dict,
)
from o2o_select.experiments.offline import (
    OfflineConfig,
    OfflineResult,
    cached_or_mapped,
    candidate_specs,
    run_offline,
)
from o2o_select.experiments.runconfig import FORMAT, OnlineConfig, RunConfig
from o2o_select.logging import get_logger
from o2o_select.rl.pool.layout import PRETRAINED_FILES, CheckpointLayout
from o2o_select.rl.scale import ScaleConfig

CONFIG_FILE = "config.json"
#: Dataset states on which live runs compare candidates' actions (strategies that need it).
PROBE_STATES = 256


#: Progress lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info


def _atomic_json(path: Path, obj: Any) -> None:
    # Strict JSON: NaN is not JSON, so an undefined number is written as null.
    atomic_write_text(
        path, dumps_strict(json.loads(json.dumps(obj, default=json_default)), indent=1)
    )


LOCK_FILE = ".lock"
#: Run folders this process holds locked: resolved path -> open lock file descriptor.
_HELD_LOCKS: dict[str, int] = {}


def lock_run_dir(run_dir: Path) -> None:
    """Lock ``run_dir`` for this process (``fcntl.flock`` on ``run_dir/.lock``).

    The lock is held until the process exits (the kernel releases it, even on
    SIGKILL), so no second process can drive the same run folder at the same
    time.  Re-entrant within one process.

    Raises
    ------
    O2OError
        Another process holds the lock; the message names its pid.
    """
    import fcntl

    key = str(run_dir.resolve())
    if key in _HELD_LOCKS:
        return
    fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.read(fd, 64).decode("ascii", "replace").strip() or "unknown"
        finally:
            os.close(fd)
        raise O2OError(
            f"{run_dir} is in use by another o2o process (pid {holder}); "
            "wait for it to finish or stop it"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    os.fsync(fd)
    _HELD_LOCKS[key] = fd


def release_run_dir(run_dir: Path) -> None:
    """Release this process's lock on ``run_dir`` (no-op if not held)."""
    fd = _HELD_LOCKS.pop(str(run_dir.resolve()), None)
    if fd is not None:
        os.close(fd)


def _foreign_entries(run_dir: Path) -> list[str]:
    return [p.name for p in run_dir.iterdir() if p.name != LOCK_FILE]


def prepare_run_dir(run_dir: Path, cfg: RunConfig | None, resume: bool) -> RunConfig:
    """Create or re-open a run folder, and lock it for this process; never overwrites another run.

    ``resume=True`` needs ``run_dir/config.json``; if ``cfg`` is given too it
    must equal the stored one.  A new run folder is made with an exclusive
    ``os.mkdir`` (an existing empty folder is accepted); either way the folder
    is locked (:func:`lock_run_dir`) before anything in it is read or written.
    """
    cpath = run_dir / CONFIG_FILE
    if resume:
        if not cpath.is_file():
            raise O2OError(f"{run_dir}: not a run folder (no {CONFIG_FILE})")
        lock_run_dir(run_dir)
        stored = load_run_config(run_dir)
        if cfg is not None and cfg != stored:
            diff = _diff(stored.to_dict(), cfg.to_dict())
            raise O2OError(f"{run_dir}: --resume with a different configuration ({diff})")
        return stored
    if cfg is None:  # pragma: no cover - callers pass one
        raise O2OError("no configuration")
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.mkdir(run_dir)
    except FileExistsError:
        _refuse_existing(run_dir)  # before the lock file is made in someone else's folder
    lock_run_dir(run_dir)
    _refuse_existing(run_dir)  # again, under the lock: another process may have been first
    pool = pool_copy(cfg, run_dir)
    if pool is not None and cfg.offline.pool is not None:
        atomic_copy(cfg.offline.pool, pool)  # before config.json: a run folder always has it
    _atomic_json(cpath, cfg.to_dict())
    return cfg


def pool_copy(cfg: RunConfig, run_dir: Path) -> Path | None:
    """The run folder's own copy of the pool file (``None`` for the default grid)."""
    if cfg.offline.pool is None:
        return None
    return run_dir / f"pool{Path(cfg.offline.pool).suffix.lower()}"


def config_sha256(cfg: RunConfig) -> str:
    """sha256 of the run-defining content of ``config.json`` (canonical JSON)."""
    text = json.dumps(cfg.to_dict(), sort_keys=True, separators=(",", ":"), default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()


def pool_sha256(specs: list[Any]) -> str:
    """sha256 of the pool's candidate specs as the run reads them (canonical JSON)."""
    text = json.dumps(
        [s.to_dict() for s in specs], sort_keys=True, separators=(",", ":"), default=json_default
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _run_specs(cfg: RunConfig, run_dir: Path) -> list[Any]:
    """The run's candidates, read from the run folder's copy of the pool."""
    pool = pool_copy(cfg, run_dir)
    if pool is not None and not pool.is_file():
        raise O2OError(
            f"{run_dir}: the run folder's copy of its pool ({pool.name}) is missing; "
            "it cannot be resumed safely"
        )
    return candidate_specs(cfg.offline, pool)


def run_candidate_names(cfg: RunConfig, run_dir: Path) -> list[str]:
    """The names of the run's candidates (from its copy of the pool)."""
    return [s.name for s in _run_specs(cfg, run_dir)]


def journal_header(cfg: RunConfig, specs: list[Any], strategy: str) -> dict[str, Any]:
    """What each strategy's journal records about the run it belongs to."""
    return {
        "strategy": strategy,
        "budget": cfg.online.budget,
        "config_sha256": config_sha256(cfg),
        "pool_sha256": pool_sha256(specs),
    }


def open_journal(path: Path, cfg: RunConfig, specs: list[Any], strategy: str) -> Journal:
    """A strategy's journal, checked against the run: its header, names and nominal costs.

    The costs make a charge that under-reports its action a refusal, so the
    budget holds whatever the journal says (issue 22).
    """
    return Journal(
        path,
        journal_header(cfg, specs, strategy),
        names=[s.name for s in specs],
        finetune_steps=cfg.online.finetune_steps,
        eval_steps=cfg.online.eval_steps,
    )


def strategy_dir(run_dir: Path, strategy: str) -> Path:
    """``run_dir/online/<strategy>``: one strategy's journal, result and candidates."""
    return run_dir / "online" / strategy


def strategy_layout(run_dir: Path, strategy: str) -> CheckpointLayout:
    """The candidates ``strategy`` fine-tunes (its own copy of the pool)."""
    return CheckpointLayout(strategy_dir(run_dir, strategy) / "candidates")


def check_resumable(cfg: RunConfig, run_dir: Path, specs: list[Any]) -> None:
    """Refuse, before any work, a resume that cannot be trusted.

    That is one whose journals do not belong to this folder's config and pool,
    or whose fine-tuned checkpoints have lost their journal.
    """
    for s in cfg.online.strategies:
        sdir = strategy_dir(run_dir, s)
        jpath = sdir / "journal.jsonl"
        paid: set[tuple[str, int]] = set()
        if jpath.is_file():
            j = open_journal(jpath, cfg, specs, s)
            j.close()
            paid = {(c["candidate"], c["checkpoint"]) for c in j.charges if c["kind"] == "finetune"}
        why = "its journal is missing" if not jpath.is_file() else "the journal never paid for it"
        for name, k, f in strategy_layout(run_dir, s).finetuned_files():
            if (name, k) not in paid:
                raise O2OError(
                    f"{sdir}: fine-tuned checkpoint {f.relative_to(run_dir)} exists but {why}; "
                    "the spent budget is unknown, so the run cannot be resumed"
                )


def load_run_config(run_dir: Path) -> RunConfig:
    """The ``RunConfig`` in ``run_dir/config.json``.

    A missing or unreadable file is refused in one line.
    """
    cpath = run_dir / CONFIG_FILE
    if not cpath.is_file():
        raise O2OError(f"{run_dir}: not a run folder (no {CONFIG_FILE})")
    raw = check_depth(load_json_text(read_input_bytes(cpath, "run config"), str(cpath)), str(cpath))
    return RunConfig.from_dict(raw, str(cpath), run_folder=True)  # refusals name cpath, key


def _refuse_existing(run_dir: Path) -> None:
    if not run_dir.is_dir():
        raise O2OError(f"{run_dir} exists and is not a folder; choose another --out")
    if (run_dir / CONFIG_FILE).exists():
        raise O2OError(
            f"{run_dir} already holds a run; continue it with --resume {run_dir} "
            "or choose another --out"
        )
    if _foreign_entries(run_dir):
        raise O2OError(f"{run_dir} exists and is not empty; choose another --out")


def _diff(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            d = _diff(va, vb, f"{prefix}{k}.")
            if d:
                out.append(d)
        elif va != vb:
            out.append(f"{prefix}{k}: stored {va!r}, given {vb!r}")
    return "; ".join(out)


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists():
        return
    with atomic_path(dst) as tmp:
        try:
            tmp.unlink()
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)


def _stage_candidates(off: OfflineResult, dst: Path) -> None:
    """Give one strategy its own copy of the pretrained candidates (hard links)."""
    for s in off.specs:
        for name in PRETRAINED_FILES:
            src = off.candidates_dir / s.name / name
            if src.is_file():
                _link_or_copy(src, dst / s.name / name)


def _history_entry(step: HistoryStep) -> dict[str, Any]:
    """The report's per-iteration keys for any strategy's history record.

    Each is ``None`` where the record has no such field; the record's other
    keys follow in order.
    """
    h = step_to_dict(step)
    return {
        "candidate": h.get("candidate"),
        "checkpoint": h.get("checkpoint"),
        "estimate": h.get("estimate"),
        "max_ucb": h.get("max_ucb"),
        "spent": h.get("spent"),
        **{
            k: v
            for k, v in h.items()
            if k not in ("candidate", "checkpoint", "estimate", "max_ucb", "spent")
        },
    }


def _live_arena(
    cfg: RunConfig, off: OfflineResult, strategy: str, cdir: Path, device: str
) -> tuple[Any, BudgetLedger]:
    """The strategy's live arena over its own candidates in ``cdir``, and its ledger."""
    from o2o_select.rl.live import LiveArena

    on = cfg.online
    ledger = BudgetLedger(on.budget)
    needs = STRATEGIES[strategy].needs
    arena = LiveArena(
        off.specs,
        str(off.buffer_path),
        cfg.offline.env,
        cdir,
        probe_states=PROBE_STATES if "probe_actions" in needs else 0,
        finetune_steps=on.finetune_steps,
        eval_steps=on.eval_steps,
        ledger=ledger,
        seed=cfg.offline.seed,
        ope=off.ope_scores(cfg.offline.ope_key),
        behavior_value=off.behavior_value,
        random_value=off.random_value,
        device=device,
    )
    return arena, ledger


def _progress_logger(
    strategy: str, strat: Any, names: list[str], ledger: BudgetLedger, resumed: int
) -> Any:
    """``on_event`` for :func:`run_strategy`: one line per new step (replayed steps are quiet)."""
    t0 = time.perf_counter()
    step = [0]

    def on_event(action: Action, outcome: Outcome) -> None:
        """Log one line for a step (fine-tuned or evaluated), unless it was replayed on resume."""
        step[0] += 1
        if step[0] <= resumed:
            return
        what = "fine-tuned" if isinstance(action, FineTune) else "evaluated"
        extra = ""
        if isinstance(action, Evaluate):
            extra = f" estimate {getattr(outcome, 'estimate', float('nan')):.2f}"
            last = strat.history[-1] if strat.history else None
            if isinstance(last, OursStep) and last.max_ucb is not None:
                extra += f", max-UCB {last.max_ucb:.2f}"
        _log(
            f"[{strategy}] {ledger.spent:>8}/{ledger.limit} {what} {names[action.candidate]} "
            f"-> checkpoint {outcome.checkpoint}{extra} ({time.perf_counter() - t0:.0f} s)"
        )

    return on_event


@dataclasses.dataclass(frozen=True)
class Tracking:
    """Where a live run logs its online steps: ``tracker`` and its folder or URI.

    ``where`` ``None``: inside the run folder, ``tensorboard/<strategy>/`` or
    ``mlruns/`` (one MLflow run per strategy).
    """

    tracker: str
    where: str | None = None

    def __post_init__(self) -> None:
        from o2o_select.tracking import TRACKERS

        if self.tracker not in TRACKERS:
            raise O2OError(f"--tracker {self.tracker!r}: choose from {', '.join(TRACKERS)}")


def make_run_tracker(tracking: Tracking, run_dir: Path, strategy: str) -> Any:
    """The tracker of one strategy's online stage."""
    from o2o_select.tracking import make_tracker

    if tracking.tracker == "tensorboard":
        base = Path(tracking.where) if tracking.where else run_dir / "tensorboard"
        return make_tracker("tensorboard", base / strategy)
    where = tracking.where or run_dir / "mlruns"
    return make_tracker("mlflow", where, run_name=f"{run_dir.name}/{strategy}")


def run_online(
    cfg: RunConfig,
    off: OfflineResult,
    run_dir: Path,
    strategy: str,
    device: str = "cpu:0",
    tracking: Tracking | None = None,
) -> dict[str, Any]:
    """One strategy's online stage in ``run_dir/online/<strategy>`` (resumable).

    With ``tracking``, each new online step is logged to TensorBoard or MLflow
    (:func:`make_run_tracker`).
    """
    on = cfg.online
    sdir = strategy_dir(run_dir, strategy)
    cdir = strategy_layout(run_dir, strategy).root
    _stage_candidates(off, cdir)
    arena, ledger = _live_arena(cfg, off, strategy, cdir, device)
    journal = open_journal(sdir / "journal.jsonl", cfg, off.specs, strategy)
    resumed = len(journal.outcomes)
    if resumed:
        _log(
            f"[{strategy}] resuming: {resumed} recorded steps, "
            f"{journal.spent} transitions already spent"
        )
    config = on.strategy_config(strategy)
    strat = make_strategy(strategy) if config is None else make_strategy(strategy, config=config)
    t0 = time.perf_counter()
    names = [s.name for s in off.specs]
    tracker = None if tracking is None else make_run_tracker(tracking, run_dir, strategy)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ForecastFallbackWarning)  # recorded in the history
            res: SelectionResult = run_strategy(
                strat,
                arena,
                seed=np.random.default_rng([cfg.offline.seed, 7]),
                on_event=_progress_logger(strategy, strat, names, ledger, resumed),
                journal=journal,
                tracker=tracker,
            )
        policy = arena.export(res.candidate, res.checkpoint, sdir / "policy.d3")
        env_steps = arena.env_steps_by_kind
    finally:
        journal.close()
        arena.close()
        if tracker is not None:
            tracker.close()
    if res.spent > on.budget:  # pragma: no cover - the ledger forbids it
        raise RuntimeError("budget exceeded")
    out = {
        "strategy": strategy,
        "budget": on.budget,
        "spent": res.spent,
        "selected": {"candidate": res.name, "checkpoint": res.checkpoint, "estimate": res.estimate},
        "history": [_history_entry(h) for h in res.history],
        "deployments": deployments(res.history),
        "env_steps_this_session": env_steps,
        "resumed_steps": resumed,
        "policy": str(policy.relative_to(run_dir)),
        "wall_s": time.perf_counter() - t0,
        "process": {"host": socket.gethostname(), "pid": os.getpid()},  # Ray task or here
    }
    decision = strat.describe()  # e.g. the arm the gate chose
    if decision is not None:
        out["decision"] = decision
    _atomic_json(sdir / "result.json", out)
    return out


def run_strategies(
    cfg: RunConfig,
    off: OfflineResult,
    run_dir: Path,
    scale: ScaleConfig,
    device: str = "cpu:0",
    tracking: Tracking | None = None,
) -> dict[str, dict[str, Any]]:
    """Every strategy's online stage, at the same time where ``scale`` has workers for it.

    The strategies share nothing online (each has its own candidates, ledger and
    journal), so they are independent tasks of :func:`~o2o_select.rl.scale.map_tasks`;
    the dataset stays behind (online work reads the replay-buffer file).
    """
    lite = dataclasses.replace(off, dataset=None)
    kwargs: dict[str, dict[str, Any]] = {
        s: {
            "cfg": cfg,
            "off": lite,
            "run_dir": run_dir,
            "strategy": s,
            "device": device,
            "tracking": tracking,
        }
        for s in cfg.online.strategies
    }
    # A strategy that finished before (its result.json exists) only re-reads its journal:
    # in-process, so resuming a finished run does not start Ray for nothing.
    names = cfg.online.strategies
    outs = cached_or_mapped(
        run_online,
        [kwargs[s] for s in names],
        [strategy_dir(run_dir, s) / "result.json" for s in names],
        scale,
        "online",
    )
    return dict(zip(names, outs, strict=True))


def run(
    cfg: RunConfig | None,
    run_dir: str | Path,
    scale: ScaleConfig | None = None,
    resume: bool = False,
    tracking: Tracking | None = None,
) -> dict[str, Any]:
    """Offline stage, then each strategy's online stage; writes the report. Resumable.

    ``tracking`` (not part of the run's config: it changes no result) logs
    each strategy's online steps; see :func:`make_run_tracker`.
    """
    run_dir = Path(run_dir)
    preloaded = None
    if cfg is not None:  # refuse bad input before anything is written
        # a resume reads the run folder's own pool and dataset: the originals may be gone
        pool = _run_specs(cfg, run_dir) if resume else candidate_specs(cfg.offline)
        cfg.online.check_budget(len(pool))
        preloaded = _check_env_and_dataset(cfg.offline, run_dir if resume else None)
    cfg = prepare_run_dir(run_dir, cfg, resume)
    specs = _run_specs(cfg, run_dir)
    if resume:
        check_resumable(cfg, run_dir, specs)
    t0 = time.perf_counter()
    off = run_offline(
        cfg.offline, run_dir, scale, dataset=preloaded, pool_file=pool_copy(cfg, run_dir)
    )
    cfg.online.check_budget(len(off.specs))
    confidence = _ope_confidence(cfg, off, run_dir)
    device = (scale or ScaleConfig(workers=1)).resolved_device()
    results = run_strategies(cfg, off, run_dir, scale or ScaleConfig(workers=1), device, tracking)
    main = results[cfg.online.strategies[0]]
    copy_checked(run_dir / main["policy"], run_dir / "policy.d3")
    from o2o_select.rl.pool import load_d3, save_safe

    save_safe(load_d3(run_dir / "policy.d3", required=True), run_dir / "policy.pt")  # + policy.json
    ranks = (
        np.argsort(
            np.argsort([-x for x in off.ope_scores(cfg.offline.ope_key)], kind="stable"),
            kind="stable",
        )
        + 1
    )
    report = {
        "format": FORMAT,
        "env": cfg.offline.env,
        "budget": cfg.online.budget,
        "strategy": main["strategy"],
        "spent": main["spent"],
        "selected": main["selected"],
        "history": main["history"],
        "policy": "policy.d3",
        "behavior_value": off.behavior_value,
        "random_value": off.random_value,
        "ope": [
            {
                "candidate": s.name,
                "algo": s.algo,
                "fqe": o["fqe"],
                "critic": o["critic"],
                "rank": int(r),
            }
            for s, o, r in zip(off.specs, off.ope, ranks, strict=True)
        ],
        "ope_key": cfg.offline.ope_key,
        "ope_confidence": confidence,
        "strategies": results,
        "dataset": off.info.get("dataset"),
        "config": cfg.to_dict(),
        "wall_s_this_session": time.perf_counter() - t0,
    }
    from o2o_select.experiments.run_report import summary_markdown, write_figures

    _atomic_json(run_dir / "report.json", report)
    atomic_write_text(run_dir / "summary.md", summary_markdown(report))
    write_figures(report, run_dir / "figures")
    return report


def _ope_confidence(cfg: RunConfig, off: OfflineResult, run_dir: Path) -> dict[str, Any] | None:
    """The OPE confidence report, written and (when untrustworthy) warned of before going online.

    ``ope-confidence.json`` in the run folder; each warning is one ``WARNING`` record of
    the ``o2o_select`` logger (one line on stderr) while progress is shown, else an
    :class:`~o2o_select.core.errors.OPEConfidenceWarning`.
    """
    from o2o_select.core.errors import OPEConfidenceWarning
    from o2o_select.logging import progress_enabled
    from o2o_select.rl.ope import confidence_report

    conf = confidence_report(
        [s.name for s in off.specs], off.ope, cfg.offline.ope_key, seed=cfg.offline.seed
    )
    if conf is None:
        return None
    d = conf.to_dict()
    _atomic_json(run_dir / "ope-confidence.json", d)
    for w in conf.warnings:
        msg = f"OPE ranking ({cfg.offline.ope_key}): {w}"
        if progress_enabled():  # the command line: one line, before any budget is spent
            get_logger(__name__).warning(f"[ope] warning: {msg}")
        else:  # a quiet caller (the Python API, tests) gets the warning object
            warnings.warn(msg, OPEConfidenceWarning, stacklevel=2)
    return d


def _check_env_and_dataset(cfg: OfflineConfig, resume_dir: Path | None = None) -> Any:
    """Refuse an unknown env or a bad dataset file; return the loaded file (or None for a kind).

    At a resume (``resume_dir``) the dataset is the one the run folder holds
    (:func:`~o2o_select.experiments.offline.held_dataset`), so the original file may be gone.
    """
    from o2o_select.experiments.offline import held_dataset
    from o2o_select.rl.datasets import KINDS, load_dataset
    from o2o_select.rl.envs import make_env

    make_env(cfg.env).close()
    held = None if resume_dir is None else held_dataset(cfg, resume_dir)
    if held is not None:
        return held
    if cfg.dataset in KINDS and not Path(cfg.dataset).exists():
        return None
    return load_dataset(cfg.dataset, cfg.env)  # missing, unreadable, NaN, wrong shapes


__all__ = ["OnlineConfig", "RunConfig", "lock_run_dir", "prepare_run_dir", "release_run_dir", "run"]

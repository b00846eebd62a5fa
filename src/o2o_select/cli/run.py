"""``o2o run``: the live pipeline (offline stage, then the online stage under a budget)."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.options import (
    FORECAST_CONFIG_KEYS,
    OFFLINE_OPTIONS,
    OFFLINE_PARSERS,
    ConfigOptions,
    forecast_option,
    with_paper,
)
from o2o_select.core.arena import PAPER_EVAL_STEPS, PAPER_FINETUNE_STEPS
from o2o_select.core.errors import O2OError
from o2o_select.experiments.runconfig import UNSET_NOTES, default_tables
from o2o_select.rl.kinds import KINDS  # imports nothing: `o2o --help` stays light
from o2o_select.rl.ope import RANKING_KEYS  # numpy only


def _live_strategy_names() -> str:
    """The registry's strategies a live run can use (``best`` needs a bank's oracle)."""
    from o2o_select.core.strategies import STRATEGIES

    names = [
        "recommended",
        *(n for n, c in STRATEGIES.items() if n != "recommended" and not c.needs_oracle),
    ]
    return ", ".join(names[:-1]) + " or " + names[-1]


_LIVE_STRATEGIES = _live_strategy_names()


def _strategies(values: list[str]) -> tuple[str, ...]:
    out: list[str] = []
    for v in values:
        out.extend(t.strip().lower() for t in v.split(",") if t.strip())
    return tuple(dict.fromkeys(out))


def _scale(
    workers: int | None, ray_address: str | None, gpus: float, device: str | None = None
) -> Any:
    from o2o_select.rl.scale import ScaleConfig

    if workers is not None and workers < 1:
        raise O2OError(f"--workers must be >= 1, got {workers}")
    if gpus < 0:
        raise O2OError(f"--gpus-per-task must be >= 0, got {gpus}")
    return ScaleConfig(workers=workers, ray_address=ray_address, gpus_per_task=gpus, device=device)


def _quiet() -> None:
    from o2o_select.rl.datasets import import_d3rlpy

    import_d3rlpy()


def _finish(report: dict[str, Any], run_dir: Path) -> None:
    from o2o_select.experiments.run_report import print_table

    print(print_table(report))
    print(f"\nrun folder: {run_dir}  (report.json, summary.md, policy.d3, figures/)")


#: ``o2o run``'s config options: parameter -> (table, key) of the run config.  Their
#: defaults are the config dataclasses' (``experiments/runconfig.py``), never repeated here:
#: an option left out keeps the ``--config`` file's value, or the dataclass default.
RUN_OPTIONS: dict[str, tuple[str, str]] = {
    **OFFLINE_OPTIONS,
    "budget": ("online", "budget"),
    "strategy": ("online", "strategies"),
    "finetune_steps": ("online", "finetune_steps"),
    "eval_steps": ("online", "eval_steps"),
    **FORECAST_CONFIG_KEYS,  # [online.forecast]: the options replay and compare share
}
OPTIONS = ConfigOptions(
    RUN_OPTIONS,
    default_tables(),
    UNSET_NOTES,
    parsers={**OFFLINE_PARSERS, "strategy": _strategies},
    required=("env", "dataset", "budget"),
    instead="--config FILE or --resume DIR",
)
_h = OPTIONS.help
#: The paper's values of the options that are not forecast settings (Section 4): the
#: pretraining steps are ``OfflineConfig``'s default, the online costs ``core.arena``'s.
PAPER = {
    "pretrain_steps": OPTIONS.defaults["offline"]["pretrain_steps"],
    "finetune_steps": PAPER_FINETUNE_STEPS,
    "eval_steps": PAPER_EVAL_STEPS,
}


_ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="Run config: a TOML file with tables offline, online and strategy.NAME "
        "(o2o config show prints one). Options given beside it override its keys.",
    ),
]
_EnvOpt = Annotated[
    str | None,
    typer.Option(
        "--env",
        help=_h(
            "env",
            "Gymnasium env id (e.g. HopperBulletEnv-v0), or a factory path "
            "package.module:factory for an env that is not registered.",
        ),
    ),
]
_DatasetOpt = Annotated[
    str | None,
    typer.Option(
        "--dataset",
        help=_h(
            "dataset",
            f"Dataset file, or a kind to make: {', '.join(KINDS)}.",
        ),
    ),
]
_BudgetOpt = Annotated[
    int | None,
    typer.Option("--budget", help=_h("budget", "Online interaction budget N (transitions).")),
]
_StrategyOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--strategy",
        help=_h(
            "strategy",
            f"{_LIVE_STRATEGIES}; repeat or comma-separate for several "
            "(the first is the main one).",
        ),
    ),
]
_PoolOpt = Annotated[str | None, typer.Option("--pool", help=_h("pool", "Pool file (JSON/TOML)."))]
_OutOpt = Annotated[
    Path | None,
    typer.Option("--out", help="Run folder (default runs/<env>-<dataset>-<time>)."),
]
_ResumeOpt = Annotated[
    Path | None, typer.Option("--resume", help="Continue the run in this folder.")
]
_SeedOpt = Annotated[int | None, typer.Option("--seed", help=_h("seed", "Seed."))]
_TrackerOpt = Annotated[
    str | None,
    typer.Option(
        "--tracker",
        help="Log each online step (estimate, forecast UCB, budget spent, switch) to "
        "tensorboard or mlflow (extras of the same names). Not part of the run's config.",
    ),
]
_TrackerDirOpt = Annotated[
    str | None,
    typer.Option(
        "--tracker-dir",
        help="TensorBoard log dir or MLflow store/URI (default: the run folder's "
        "tensorboard/ or mlruns/).",
    ),
]
_PretrainStepsOpt = Annotated[
    int | None,
    typer.Option(
        "--pretrain-steps",
        help=_h(
            "pretrain_steps",
            with_paper("Offline gradient steps per candidate.", PAPER["pretrain_steps"]),
        ),
    ),
]
_OpeStepsOpt = Annotated[
    int | None,
    typer.Option("--ope-steps", help=_h("ope_steps", "FQE gradient steps per candidate.")),
]
_OpeKeyOpt = Annotated[
    str | None,
    typer.Option("--ope-key", help=_h("ope_key", f"Ranking estimate: {', '.join(RANKING_KEYS)}.")),
]
_FinetuneStepsOpt = Annotated[
    int | None,
    typer.Option(
        "--finetune-steps",
        help=_h(
            "finetune_steps",
            with_paper("Transitions per fine-tuning iteration.", PAPER["finetune_steps"]),
        ),
    ),
]
_EvalStepsOpt = Annotated[
    int | None,
    typer.Option(
        "--eval-steps",
        help=_h("eval_steps", with_paper("Transitions per evaluation.", PAPER["eval_steps"])),
    ),
]
_DatasetSizeOpt = Annotated[
    int | None,
    typer.Option("--dataset-size", help=_h("dataset_size", "Transitions of a made dataset.")),
]
_SacStepsOpt = Annotated[
    int | None,
    typer.Option("--sac-steps", help=_h("sac_steps", "Behaviour-SAC steps for a made dataset.")),
]
_SacHiddenOpt = Annotated[
    str | None,
    typer.Option("--sac-hidden", help=_h("sac_hidden", "Behaviour-SAC hidden sizes.")),
]
_HiddenOpt = Annotated[
    str | None,
    typer.Option(
        "--hidden",
        help=_h(
            "hidden", "Hidden sizes of every candidate network, e.g. 64,64 (default grid only)."
        ),
    ),
]
_BatchSizeOpt = Annotated[
    int | None,
    typer.Option(
        "--batch-size",
        help=_h("batch_size", "Default batch size of the grid (halved in its 'half' settings)."),
    ),
]
_FqeHiddenOpt = Annotated[
    str | None, typer.Option("--fqe-hidden", help=_h("fqe_hidden", "FQE hidden sizes."))
]
# The forecast options: declared once (cli/options.py), here without defaults of their own.
_ModelOpt = Annotated[str | None, forecast_option("model", OPTIONS)]
_SimulationsOpt = Annotated[int | None, forecast_option("simulations", OPTIONS)]
_QuantileOpt = Annotated[float | None, forecast_option("quantile", OPTIONS)]
_PseudoOpt = Annotated[int | None, forecast_option("pseudo", OPTIONS)]
_MaxRootOpt = Annotated[float | None, forecast_option("max_root", OPTIONS)]
_UnfittableOpt = Annotated[str | None, forecast_option("unfittable", OPTIONS)]
_StandardizeOpt = Annotated[bool | None, forecast_option("standardize", OPTIONS)]
_WorkersOpt = Annotated[
    int | None,
    typer.Option("--workers", help="Parallel per-candidate tasks (1 = no Ray; default all cores)."),
]
_RayAddressOpt = Annotated[
    str | None, typer.Option("--ray-address", help="Existing Ray cluster (e.g. auto).")
]
_GpusPerTaskOpt = Annotated[
    float, typer.Option("--gpus-per-task", help="GPUs per task on a cluster.")
]
_DeviceOpt = Annotated[
    str | None,
    typer.Option(
        "--device", help="torch device (default cuda:0 with --gpus-per-task, else cpu:0)."
    ),
]


@app.command("run")
def run_cmd(
    ctx: typer.Context,
    config: _ConfigOpt = None,
    env: _EnvOpt = None,
    dataset: _DatasetOpt = None,
    budget: _BudgetOpt = None,
    strategy: _StrategyOpt = None,
    pool: _PoolOpt = None,
    out: _OutOpt = None,
    resume: _ResumeOpt = None,
    seed: _SeedOpt = None,
    pretrain_steps: _PretrainStepsOpt = None,
    ope_steps: _OpeStepsOpt = None,
    ope_key: _OpeKeyOpt = None,
    finetune_steps: _FinetuneStepsOpt = None,
    eval_steps: _EvalStepsOpt = None,
    dataset_size: _DatasetSizeOpt = None,
    sac_steps: _SacStepsOpt = None,
    sac_hidden: _SacHiddenOpt = None,
    hidden: _HiddenOpt = None,
    batch_size: _BatchSizeOpt = None,
    fqe_hidden: _FqeHiddenOpt = None,
    model: _ModelOpt = None,
    simulations: _SimulationsOpt = None,
    quantile: _QuantileOpt = None,
    pseudo: _PseudoOpt = None,
    max_root: _MaxRootOpt = None,
    unfittable: _UnfittableOpt = None,
    standardize: _StandardizeOpt = None,
    workers: _WorkersOpt = None,
    ray_address: _RayAddressOpt = None,
    gpus_per_task: _GpusPerTaskOpt = 0.0,
    device: _DeviceOpt = None,
    tracker: _TrackerOpt = None,
    tracker_dir: _TrackerDirOpt = None,
) -> None:
    """Offline stage, then the online stage under a budget; writes a run folder."""
    from o2o_select.experiments.live_run import Tracking, prepare_run_dir, run

    if tracker_dir is not None and tracker is None:
        raise O2OError("--tracker-dir needs --tracker tensorboard or --tracker mlflow")
    tracking = None if tracker is None else Tracking(tracker, tracker_dir)

    if resume is None:  # refused before any heavy import: a usage error costs no d3rlpy start-up
        cfg = _run_config(ctx, config)
    elif out is not None and Path(out) != resume:
        raise O2OError("give either --out or --resume, not both")
    _quiet()
    scale = _scale(workers, ray_address, gpus_per_task, device)
    if resume is not None:
        stored = prepare_run_dir(resume, None, resume=True)
        _check_resume(ctx, stored, config)
        _check_env_consent(stored.offline.env, env, f"{resume / 'config.json'}")
        with _resume_hint(resume):
            report = run(stored, resume, scale, resume=True, tracking=tracking)
        _finish(report, resume)
        return
    off = cfg.offline
    _check_env_consent(off.env, env, str(config))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    label = off.env.replace(":", "-")
    run_dir = out or Path("runs") / f"{label}-{Path(off.dataset).stem}-{stamp}"
    with _resume_hint(run_dir):
        report = run(cfg, run_dir, scale, tracking=tracking)
    _finish(report, run_dir)


def _check_env_consent(env: str, given: str | None, where: str) -> None:
    """A factory path imports and runs a module: only one named by ``--env`` itself is used.

    One from a file (``--config``, or ``config.json`` at ``--resume``) is
    refused unless ``--env`` repeats it, so a run folder or config from
    elsewhere cannot run code by being resumed.
    """
    from o2o_select.rl.envs import is_factory_path

    if is_factory_path(env) and given != env:
        raise O2OError(
            f"{where}: env {env!r} is a factory path, which imports and runs that module; "
            f"give --env {env} to allow it"
        )


def _run_config(ctx: typer.Context, config: Path | None) -> Any:
    """The run config of a new run: the ``--config`` file (if any) with the options over it."""
    from o2o_select.experiments.runconfig import RunConfig

    return OPTIONS.build(ctx, config, RunConfig.from_dict)


def _check_resume(ctx: typer.Context, stored: Any, config: Path | None) -> None:
    """``--config`` and options given with ``--resume`` must agree with the stored run."""
    from o2o_select.experiments.runconfig import differences, refuse_old_layout

    tables, where = OPTIONS.tables(ctx, config, require=False)
    refuse_old_layout(tables, where)  # an o2o-run/1 file is named as such, not diffed key by key
    diffs = differences(stored, tables)
    if diffs:
        raise O2OError(f"--resume: the run's configuration cannot change ({'; '.join(diffs)})")


@contextlib.contextmanager
def _resume_hint(run_dir: Path) -> Iterator[None]:
    """On Ctrl-C, say how to continue (the journal keeps everything done so far)."""
    try:
        yield
    except KeyboardInterrupt:
        if (run_dir / "config.json").is_file():
            print(f"\nstopped; continue with: o2o run --resume {run_dir}", file=sys.stderr)
        raise

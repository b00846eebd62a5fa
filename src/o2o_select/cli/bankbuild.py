"""``o2o bank build``: a curve bank from live fine-tuning of every candidate."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli.bank import bank_app
from o2o_select.cli.options import (
    OFFLINE_OPTIONS,
    OFFLINE_PARSERS,
    ConfigOptions,
    QuietOpt,
)
from o2o_select.core.configio import defaults_of
from o2o_select.core.errors import O2OError
from o2o_select.experiments.runconfig import UNSET_NOTES
from o2o_select.rl.kinds import KINDS  # imports nothing: `o2o --help` stays light
from o2o_select.rl.ope import RANKING_KEYS  # numpy only, as _defaults' OfflineConfig


def default_run_dir(bank: Path) -> Path:
    """``BANK`` without ``.gz``/``.json``, plus ``.run``: the default run folder."""
    name = bank.name.removesuffix(".gz").removesuffix(".json")
    return bank.with_name(name + ".run")


#: ``o2o bank build``'s config options: parameter -> (table, key) of
#: :class:`~o2o_select.experiments.bankbuild.BankBuildConfig`'s tables, whose dataclasses
#: hold every default (``explore_std`` and ``probe_states`` are set in a ``--config`` file).
BUILD_OPTIONS: dict[str, tuple[str, str]] = {
    **OFFLINE_OPTIONS,
    "iterations": ("bank", "iterations"),
    "eval_episodes": ("bank", "eval_episodes"),
    "finetune_steps": ("bank", "finetune_steps"),
    "eval_steps": ("bank", "eval_steps"),
}


def _defaults() -> dict[str, dict[str, Any]]:
    from o2o_select.experiments.bankbuild import BankConfig
    from o2o_select.experiments.offline import OfflineConfig

    return {"offline": defaults_of(OfflineConfig), "bank": defaults_of(BankConfig)}


OPTIONS = ConfigOptions(
    BUILD_OPTIONS,
    _defaults(),
    {**UNSET_NOTES, "bank.eval_steps": "unset: --finetune-steps"},
    parsers=OFFLINE_PARSERS,
    required=("env", "dataset"),
)
_h = OPTIONS.help


_OutputOpt = Annotated[Path, typer.Option("--output", "-o", help="Bank file (.json or .json.gz).")]
_ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="Bank-build config: a TOML file with tables offline (as in a run config) and "
        f"bank (as in an experiment config: {', '.join(OPTIONS.defaults['bank'])}). "
        "Options given beside it override its keys.",
    ),
]
_EnvOpt = Annotated[
    str | None, typer.Option(help=_h("env", "gymnasium env id, e.g. HopperBulletEnv-v0."))
]
_DatasetOpt = Annotated[
    str | None,
    typer.Option(
        help=_h(
            "dataset",
            "Dataset file (D4RL/Minari HDF5, d3rlpy dump) or a kind "
            f"({', '.join(KINDS)}) to make in the run folder.",
        )
    ),
]
_IterationsOpt = Annotated[
    int | None,
    typer.Option(
        "--iterations",
        "-J",
        help=_h("iterations", "Fine-tuning iterations J (checkpoints 0..J)."),
    ),
]
_EvalEpisodesOpt = Annotated[
    int | None,
    typer.Option(
        "--eval-episodes",
        "-M",
        help=_h("eval_episodes", "Full evaluation episodes per checkpoint."),
    ),
]
_RunDirOpt = Annotated[
    Path | None,
    typer.Option("--out", help="Run folder (resumable; shared with `o2o run`); default BANK.run."),
]
_PoolOpt = Annotated[str | None, typer.Option(help=_h("pool", "Pool file (.json/.toml)."))]
_HiddenOpt = Annotated[
    str | None, typer.Option(help=_h("hidden", "Grid networks' hidden sizes, e.g. 32,32."))
]
_BatchSizeOpt = Annotated[int | None, typer.Option(help=_h("batch_size", "Grid batch size."))]
_PretrainStepsOpt = Annotated[
    int | None, typer.Option(help=_h("pretrain_steps", "Offline pretraining gradient steps."))
]
_OpeStepsOpt = Annotated[int | None, typer.Option(help=_h("ope_steps", "FQE gradient steps."))]
_FinetuneStepsOpt = Annotated[
    int | None,
    typer.Option(help=_h("finetune_steps", "Online transitions per fine-tuning iteration.")),
]
_EvalStepsOpt = Annotated[
    int | None,
    typer.Option(help=_h("eval_steps", "Nominal transitions a replay charges per evaluation.")),
]
_DatasetSizeOpt = Annotated[
    int | None,
    typer.Option(help=_h("dataset_size", "Transitions of a dataset made from a kind.")),
]
_SacStepsOpt = Annotated[
    int | None, typer.Option(help=_h("sac_steps", "Behaviour-SAC steps for a made dataset."))
]
_SeedOpt = Annotated[int | None, typer.Option(help=_h("seed", "Master seed."))]
_SacHiddenOpt = Annotated[
    str | None, typer.Option(help=_h("sac_hidden", "Behaviour-SAC hidden sizes."))
]
_FqeHiddenOpt = Annotated[str | None, typer.Option(help=_h("fqe_hidden", "FQE hidden sizes."))]
_OpeKeyOpt = Annotated[
    str | None,
    typer.Option(help=_h("ope_key", f"Ranking estimate: {', '.join(RANKING_KEYS)}.")),
]
_WorkersOpt = Annotated[
    int | None,
    typer.Option(help="Parallel candidate tasks (1 = in-process, >1 = Ray; default: all cores)."),
]
_RayAddressOpt = Annotated[
    str | None, typer.Option(help="Existing Ray cluster (auto, ray://host:port).")
]


@bank_app.command("build")
def build(
    ctx: typer.Context,
    out: _OutputOpt,
    config: _ConfigOpt = None,
    env: _EnvOpt = None,
    dataset: _DatasetOpt = None,
    iterations: _IterationsOpt = None,
    eval_episodes: _EvalEpisodesOpt = None,
    run_dir: _RunDirOpt = None,
    pool: _PoolOpt = None,
    hidden: _HiddenOpt = None,
    batch_size: _BatchSizeOpt = None,
    pretrain_steps: _PretrainStepsOpt = None,
    ope_steps: _OpeStepsOpt = None,
    finetune_steps: _FinetuneStepsOpt = None,
    eval_steps: _EvalStepsOpt = None,
    dataset_size: _DatasetSizeOpt = None,
    sac_steps: _SacStepsOpt = None,
    seed: _SeedOpt = None,
    sac_hidden: _SacHiddenOpt = None,
    fqe_hidden: _FqeHiddenOpt = None,
    ope_key: _OpeKeyOpt = None,
    workers: _WorkersOpt = None,
    ray_address: _RayAddressOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Pretrain (or reuse) the pool, fine-tune every candidate J times, record every checkpoint."""
    cfg = _build_config(ctx, config)
    _check_inputs(cfg, out, workers)
    if run_dir is not None and run_dir.name.endswith((".json", ".json.gz")):
        # Every other command's --out is its output; here it is the run folder.
        raise O2OError(f"--out {run_dir}: that is the run folder; the bank file is -o/--output")
    from o2o_select.experiments.bankbuild import build_bank
    from o2o_select.logging import verbosity
    from o2o_select.rl.scale import ScaleConfig

    scale = ScaleConfig(workers=workers, ray_address=ray_address)
    with verbosity(logging.WARNING if quiet else None):
        build_bank(cfg, out, run_dir if run_dir is not None else default_run_dir(out), scale)
    typer.echo(str(out))


def _check_inputs(cfg: Any, out: Path, workers: int | None) -> None:
    """Refuse, before any work, bad ``--workers``, a missing dataset/pool or output folder."""
    if workers is not None and workers < 1:
        raise O2OError(f"--workers: must be >= 1, got {workers}")
    off = cfg.offline
    if off.dataset not in KINDS and not Path(off.dataset).exists():
        raise O2OError(
            f"--dataset {off.dataset!r}: no such file, and not a kind ({', '.join(KINDS)})"
        )
    if off.pool is not None and not Path(off.pool).is_file():
        raise O2OError(f"--pool {off.pool!r}: no such file")
    if not out.parent.is_dir():
        raise O2OError(f"--output {out}: folder {out.parent} does not exist")


def _build_config(ctx: typer.Context, config: Path | None) -> Any:
    """The ``--config`` file's tables (if any) with the given options over them."""
    from o2o_select.experiments.bankbuild import BankBuildConfig

    return OPTIONS.build(ctx, config, BankBuildConfig.from_dict)

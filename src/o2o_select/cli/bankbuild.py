"""``o2o bank build``: a curve bank from live fine-tuning of every candidate."""

from __future__ import annotations

from dataclasses import MISSING, fields
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli.bank import bank_app
from o2o_select.cli.options import OFFLINE_OPTIONS, OFFLINE_PARSERS, ConfigOptions, flag
from o2o_select.core.configio import field_default
from o2o_select.core.errors import O2OError
from o2o_select.rl.kinds import KINDS  # imports nothing: `o2o --help` stays light


def default_run_dir(bank: Path) -> Path:
    """``BANK`` without ``.gz``/``.json``, plus ``.run``: the default run folder."""
    name = bank.name.removesuffix(".gz").removesuffix(".json")
    return bank.with_name(name + ".run")


#: ``o2o bank build``'s config options: parameter -> (table, key) of
#: :class:`~o2o_select.experiments.bankbuild.BankBuildConfig`'s tables, whose dataclasses
#: hold every default (``explore_std`` is set in a ``--config`` file).
BUILD_OPTIONS: dict[str, tuple[str, str]] = {
    **OFFLINE_OPTIONS,
    "iterations": ("bank", "iterations"),
    "eval_episodes": ("bank", "eval_episodes"),
    "finetune_steps": ("bank", "finetune_steps"),
    "eval_steps": ("bank", "eval_steps"),
}


def _defaults() -> dict[str, dict[str, Any]]:
    from o2o_select.experiments.bankbuild import BankBuildConfig
    from o2o_select.experiments.runconfig import default_tables

    bank = {
        f.name: None if (v := field_default(f)) is MISSING else v
        for f in fields(BankBuildConfig)
        if f.name != "offline"
    }
    return {"offline": default_tables()["offline"], "bank": bank}


OPTIONS = ConfigOptions(
    BUILD_OPTIONS,
    _defaults(),
    {
        "offline.pool": "unset: the paper's grid",
        "offline.hidden_units": "unset: d3rlpy's default networks",
        "offline.batch_size": "unset: d3rlpy's default batch sizes",
        "bank.eval_steps": "unset: --finetune-steps",
    },
    parsers=OFFLINE_PARSERS,
)
_h = OPTIONS.help


@bank_app.command("build")
def build(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--output", "-o", help="Bank file (.json or .json.gz).")],
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="Bank-build config: a TOML file with tables offline (as in a run config) and "
            "bank (iterations, eval_episodes, finetune_steps, eval_steps, explore_std). "
            "Options given beside it override its keys.",
        ),
    ] = None,
    env: Annotated[
        str | None, typer.Option(help=_h("env", "gymnasium env id, e.g. HopperBulletEnv-v0."))
    ] = None,
    dataset: Annotated[
        str | None,
        typer.Option(
            help=_h(
                "dataset",
                "Dataset file (D4RL/Minari HDF5, d3rlpy dump) or a kind "
                "(random, medium, medium-replay, medium-expert, expert) "
                "to make in the run folder.",
            )
        ),
    ] = None,
    iterations: Annotated[
        int | None,
        typer.Option(
            "--iterations",
            "-J",
            help=_h("iterations", "Fine-tuning iterations J (checkpoints 0..J)."),
        ),
    ] = None,
    eval_episodes: Annotated[
        int | None,
        typer.Option(
            "--eval-episodes",
            "-M",
            help=_h("eval_episodes", "Full evaluation episodes per checkpoint."),
        ),
    ] = None,
    run_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Run folder (resumable; shared with `o2o run`); default BANK.run."
        ),
    ] = None,
    pool: Annotated[str | None, typer.Option(help=_h("pool", "Pool file (.json/.toml)."))] = None,
    hidden: Annotated[
        str | None, typer.Option(help=_h("hidden", "Grid networks' hidden sizes, e.g. 32,32."))
    ] = None,
    batch_size: Annotated[
        int | None, typer.Option(help=_h("batch_size", "Grid batch size."))
    ] = None,
    pretrain_steps: Annotated[
        int | None, typer.Option(help=_h("pretrain_steps", "Offline pretraining gradient steps."))
    ] = None,
    ope_steps: Annotated[
        int | None, typer.Option(help=_h("ope_steps", "FQE gradient steps."))
    ] = None,
    finetune_steps: Annotated[
        int | None,
        typer.Option(help=_h("finetune_steps", "Online transitions per fine-tuning iteration.")),
    ] = None,
    eval_steps: Annotated[
        int | None,
        typer.Option(help=_h("eval_steps", "Nominal transitions a replay charges per evaluation.")),
    ] = None,
    dataset_size: Annotated[
        int | None,
        typer.Option(help=_h("dataset_size", "Transitions of a dataset made from a kind.")),
    ] = None,
    sac_steps: Annotated[
        int | None, typer.Option(help=_h("sac_steps", "Behaviour-SAC steps for a made dataset."))
    ] = None,
    seed: Annotated[int | None, typer.Option(help=_h("seed", "Master seed."))] = None,
    sac_hidden: Annotated[
        str | None, typer.Option(help=_h("sac_hidden", "Behaviour-SAC hidden sizes."))
    ] = None,
    fqe_hidden: Annotated[
        str | None, typer.Option(help=_h("fqe_hidden", "FQE hidden sizes."))
    ] = None,
    ope_key: Annotated[
        str | None, typer.Option(help=_h("ope_key", "Ranking estimate: fqe or critic."))
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Parallel candidate tasks (1 = in-process, >1 = Ray; default: all cores)."
        ),
    ] = None,
    ray_address: Annotated[
        str | None, typer.Option(help="Existing Ray cluster (auto, ray://host:port).")
    ] = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress lines on stderr.")
    ] = False,
) -> None:
    """Pretrain (or reuse) the pool, fine-tune every candidate J times, record every checkpoint."""
    cfg = _build_config(ctx, config)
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
    from o2o_select.experiments.bankbuild import build_bank
    from o2o_select.rl.scale import ScaleConfig

    scale = ScaleConfig(workers=workers, ray_address=ray_address)
    build_bank(
        cfg,
        out,
        run_dir if run_dir is not None else default_run_dir(out),
        scale,
        progress=not quiet,
    )
    typer.echo(str(out))


def _build_config(ctx: typer.Context, config: Path | None) -> Any:
    """The ``--config`` file's tables (if any) with the given options over them."""
    from o2o_select.core.configio import load_toml
    from o2o_select.experiments.bankbuild import BankBuildConfig
    from o2o_select.experiments.runconfig import merge

    given = OPTIONS.overrides(ctx.params)
    if config is None:
        need = ("env", "dataset", "iterations", "eval_episodes")
        missing = [flag(ctx, p) for p in need if ctx.params[p] is None]
        if missing:
            raise O2OError(f"missing {', '.join(missing)} (or give --config FILE)")
    raw = merge(load_toml(config), given) if config is not None else given
    try:
        return BankBuildConfig.from_dict(raw, str(config) if config is not None else "options")
    except O2OError as e:
        raise OPTIONS.name_option(ctx, e) from None

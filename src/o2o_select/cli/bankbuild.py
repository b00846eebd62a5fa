"""``o2o bank build``: a curve bank from live fine-tuning of every candidate."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from o2o_select.cli.bank import bank_app
from o2o_select.cli.options import parse_sizes
from o2o_select.core.errors import O2OError
from o2o_select.rl.kinds import KINDS  # imports nothing: `o2o --help` stays light


def default_run_dir(bank: Path) -> Path:
    """``BANK`` without ``.gz``/``.json``, plus ``.run``: the default run folder."""
    name = bank.name.removesuffix(".gz").removesuffix(".json")
    return bank.with_name(name + ".run")


@bank_app.command("build")
def build(
    env: Annotated[str, typer.Option(help="gymnasium env id, e.g. HopperBulletEnv-v0.")],
    dataset: Annotated[
        str,
        typer.Option(
            help="Dataset file (D4RL/Minari HDF5, d3rlpy dump) or a kind "
            "(random, medium, medium-replay, medium-expert, expert) "
            "to make in the run folder."
        ),
    ],
    iterations: Annotated[
        int, typer.Option("--iterations", "-J", help="Fine-tuning iterations J (checkpoints 0..J).")
    ],
    eval_episodes: Annotated[
        int, typer.Option("--eval-episodes", "-M", help="Full evaluation episodes per checkpoint.")
    ],
    out: Annotated[Path, typer.Option("--output", "-o", help="Bank file (.json or .json.gz).")],
    run_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Run folder (resumable; shared with `o2o run`); default BANK.run."
        ),
    ] = None,
    pool: Annotated[
        str | None, typer.Option(help="Pool file (.json/.toml); default: the paper's grid.")
    ] = None,
    hidden: Annotated[
        str | None, typer.Option(help="Grid networks' hidden sizes, e.g. 32,32.")
    ] = None,
    batch_size: Annotated[int | None, typer.Option(help="Grid batch size.")] = None,
    pretrain_steps: Annotated[
        int, typer.Option(help="Offline pretraining gradient steps.")
    ] = 200_000,
    ope_steps: Annotated[int, typer.Option(help="FQE gradient steps.")] = 100_000,
    finetune_steps: Annotated[
        int, typer.Option(help="Online transitions per fine-tuning iteration.")
    ] = 10_000,
    eval_steps: Annotated[
        int | None,
        typer.Option(
            help="Nominal transitions a replay charges per evaluation; default --finetune-steps."
        ),
    ] = None,
    dataset_size: Annotated[
        int, typer.Option(help="Transitions of a dataset made from a kind.")
    ] = 1_000_000,
    sac_steps: Annotated[
        int, typer.Option(help="Behaviour-SAC steps for a made dataset.")
    ] = 1_000_000,
    seed: Annotated[int, typer.Option(help="Master seed.")] = 0,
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
    for opt, v in (
        ("--iterations", iterations),
        ("--eval-episodes", eval_episodes),
        ("--pretrain-steps", pretrain_steps),
        ("--ope-steps", ope_steps),
        ("--finetune-steps", finetune_steps),
        ("--dataset-size", dataset_size),
        ("--sac-steps", sac_steps),
    ):
        if v < 1:
            raise O2OError(f"{opt}: must be >= 1, got {v}")
    for opt, w in (
        ("--eval-steps", eval_steps),
        ("--batch-size", batch_size),
        ("--workers", workers),
    ):
        if w is not None and w < 1:
            raise O2OError(f"{opt}: must be >= 1, got {w}")
    if dataset not in KINDS and not Path(dataset).exists():
        raise O2OError(f"--dataset {dataset!r}: no such file, and not a kind ({', '.join(KINDS)})")
    if pool is not None and not Path(pool).is_file():
        raise O2OError(f"--pool {pool!r}: no such file")
    if not out.parent.is_dir():
        raise O2OError(f"--output {out}: folder {out.parent} does not exist")
    sizes = parse_sizes(hidden) if hidden is not None else None

    from o2o_select.experiments.bankbuild import BankBuildConfig, build_bank
    from o2o_select.experiments.offline import OfflineConfig
    from o2o_select.rl.scale import ScaleConfig

    cfg = BankBuildConfig(
        offline=OfflineConfig(
            env=env,
            dataset=dataset,
            seed=seed,
            dataset_size=dataset_size,
            sac_steps=sac_steps,
            pool=pool,
            hidden_units=sizes,
            batch_size=batch_size,
            pretrain_steps=pretrain_steps,
            ope_steps=ope_steps,
        ),
        iterations=iterations,
        eval_episodes=eval_episodes,
        finetune_steps=finetune_steps,
        eval_steps=eval_steps,
    )
    scale = ScaleConfig(workers=workers, ray_address=ray_address)
    build_bank(
        cfg,
        out,
        run_dir if run_dir is not None else default_run_dir(out),
        scale,
        progress=not quiet,
    )
    typer.echo(str(out))

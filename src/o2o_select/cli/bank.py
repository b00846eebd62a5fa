"""``o2o bank synth|validate|info`` and ``o2o plot``: make, check, inspect and draw curve banks."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from o2o_select.cli import app
from o2o_select.cli.options import QuietOpt, check_out_file, parse_sizes
from o2o_select.core import escape
from o2o_select.core.bank import BankError, load_bank, read_bank_json, validate_bank, write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.synth import (
    MAX_SYNTH_EPISODES,
    SYNTH_DATASETS,
    SYNTH_ENVS,
    synth_bank,
    synth_episodes,
)

bank_app = typer.Typer(help="Curve banks: make, check, inspect.", no_args_is_help=True)
app.add_typer(bank_app, name="bank")


@bank_app.command("synth")
def synth(
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", help="Output file (.json or .json.gz); a directory with --grid."
        ),
    ],
    env: Annotated[str, typer.Option(help="Environment name.")] = "SynthHopper-v0",
    dataset: Annotated[
        str, typer.Option(help="Dataset name (random, medium-replay, medium, medium-expert).")
    ] = "medium",
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    candidates: Annotated[int, typer.Option(help="Number of candidates K.")] = 16,
    checkpoints: Annotated[
        int, typer.Option(help="Checkpoints per candidate J (j = 0 is pretrained).")
    ] = 33,
    episodes: Annotated[int, typer.Option(help="Evaluation episodes per checkpoint.")] = 100,
    grid: Annotated[
        bool, typer.Option("--grid", help="Write all 4 envs x 4 datasets into the directory OUT.")
    ] = False,
    bank_seeds: Annotated[
        int,
        typer.Option(
            "--bank-seeds",
            help="With --grid: seeds seed..seed+n-1 per (env, dataset), "
            "like the paper's 4 training seeds.",
        ),
    ] = 1,
) -> None:
    """Write a synthetic curve bank (or, with --grid, 16 of them per seed)."""
    if bank_seeds < 1:
        raise O2OError(f"--bank-seeds must be >= 1, got {bank_seeds}")
    for opt, size in (("--candidates", candidates), ("--checkpoints", checkpoints),
                      ("--episodes", episodes)):  # fmt: skip
        if size < 1:
            raise O2OError(f"{opt} must be >= 1, got {size}")
    total = synth_episodes(candidates, checkpoints, episodes)
    if total > MAX_SYNTH_EPISODES:  # refused before any folder is made
        raise O2OError(
            f"--candidates {candidates} x --checkpoints {checkpoints} x --episodes {episodes}: "
            f"{total:,} episodes to draw, at most {MAX_SYNTH_EPISODES:,}"
        )
    if grid:
        out.mkdir(parents=True, exist_ok=True)
        jobs = [
            (e, d, s, out / f"{e}-{d}-s{s}.json.gz")
            for e in SYNTH_ENVS
            for d in SYNTH_DATASETS
            for s in range(seed, seed + bank_seeds)
        ]
    else:
        jobs = [(env, dataset, seed, check_out_file(out))]
    for e, d, sd, path in jobs:
        bank = synth_bank(
            e,
            d,
            sd,
            n_candidates=candidates,
            n_checkpoints=checkpoints,
            episodes_per_checkpoint=episodes,
        )
        typer.echo(str(write_bank(bank, path)))


@bank_app.command("validate")
def validate(
    banks: Annotated[list[Path], typer.Argument(help="Curve bank files (.json or .json.gz).")],
    budget: Annotated[
        int | None, typer.Option(help="Also require enough checkpoints for this budget.")
    ] = None,
) -> None:
    """Check curve banks against o2o-curve-bank/1; exit 1 if any is invalid."""
    bad = 0
    for path in banks:
        try:
            problems = validate_bank(read_bank_json(path), str(path), budget)
        except BankError as e:
            problems = [str(e)]
        for msg in problems:
            typer.echo(escape.terminal(msg), err=True)
        if problems:
            bad += 1
        else:
            typer.echo(f"{escape.terminal(path)}: ok")
    if bad:
        # SystemExit, not typer.Exit: the o2o entry point runs click with
        # standalone_mode=False, where typer.Exit's code is returned, not raised.
        raise SystemExit(1)


@bank_app.command("info")
def info(
    bank_path: Annotated[Path, typer.Argument(metavar="BANK", help="Curve bank file.")],
    budget: Annotated[
        int | None, typer.Option(help="Also show the oracle v* for this budget.")
    ] = None,
) -> None:
    """Summarise a curve bank: sizes, v_B, random value and every candidate."""
    bank = load_bank(bank_path)
    v = bank.values()
    names = [escape.terminal(c.name) for c in bank.candidates]  # free text: no raw controls
    lines = [
        f"file            {escape.terminal(bank_path)}",
        f"env             {escape.terminal(bank.env)}",
        f"dataset         {escape.terminal(bank.dataset)}",
        f"seed            {bank.seed}",
        f"candidates K    {bank.n_candidates}",
        f"checkpoints J   {bank.n_checkpoints} (j = 0 .. {bank.n_checkpoints - 1})",
        f"finetune_steps  {bank.finetune_steps}",
        f"eval_steps      {bank.eval_steps}",
        f"behavior value  {bank.behavior_value:.1f}",
        f"random value    {bank.random_value:.1f}",
    ]
    if budget is not None:
        i, j, vs = bank.oracle(budget)
        lines.append(f"oracle v*       {vs:.1f} ({names[i]}, j={j}) at budget {budget}")
    width = max(len(n) for n in names)
    lines.append("")
    lines.append(
        f"{'i':>3}  {'name':<{width}}  {'ope':>10}  {'v_0':>8}  {'v_max':>8}  {'j_max':>5}  shape"
    )
    for i, c in enumerate(bank.candidates):
        jm = int(np.argmax(v[i]))
        shape = escape.terminal(c.extra.get("shape", "-"))
        lines.append(
            f"{i:>3}  {names[i]:<{width}}  {c.ope:>10.2f}  "
            f"{v[i, 0]:>8.1f}  {v[i, jm]:>8.1f}  {jm:>5}  {shape}"
        )
    typer.echo("\n".join(lines))


@bank_app.command("attach-ope")
def attach_ope(
    bank_path: Annotated[Path, typer.Argument(metavar="BANK", help="Curve bank file.")],
    kept: Annotated[
        Path,
        typer.Argument(metavar="KEPT", help="The bank's kept pool (o2o experiment --keep)."),
    ],
    out: Annotated[Path, typer.Option(help="Where to write the bank (may be BANK).")],
    ope_steps: Annotated[int, typer.Option(help="FQE gradient steps per candidate.")] = 20_000,
    ope_key: Annotated[
        str, typer.Option(help="The estimate that becomes the bank's ope.")
    ] = "fqe-bounded",
    fqe_hidden: Annotated[str, typer.Option(help="FQE hidden units, comma-separated.")] = "64,64",
    snapshots: Annotated[
        str, typer.Option(help="Also record FQE at these step counts (comma-separated).")
    ] = "",
    workers: Annotated[int | None, typer.Option(help="Parallel FQE runs (Ray when > 1).")] = None,
    quiet: QuietOpt = False,
) -> None:
    """Estimate OPE anew on a bank's kept pool and attach it, without rebuilding the bank."""
    from o2o_select.experiments.attach import attach_kept
    from o2o_select.rl.scale import ScaleConfig

    path = attach_kept(
        bank_path, kept, ope_steps, ope_key, out,
        fqe_hidden=parse_sizes(fqe_hidden, "--fqe-hidden"),
        snapshots=parse_sizes(snapshots, "--snapshots") if snapshots else (),
        scale=ScaleConfig(workers=workers), progress=False if quiet else None,
    )  # fmt: skip
    typer.echo(str(path))


@app.command("plot")
def plot(
    bank_path: Annotated[Path, typer.Argument(metavar="BANK", help="Curve bank file.")],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Image file (default: BANK with .png).")
    ] = None,
    budget: Annotated[
        int | None, typer.Option(help="Draw only checkpoints reachable within this budget.")
    ] = None,
) -> None:
    """Plot a curve bank's value curves (the paper's Figure 2)."""
    from o2o_select.experiments.plots import plot_bank

    if out is not None:
        check_out_file(out)  # before the bank is read and drawn
    bank = load_bank(bank_path)
    if out is None:
        name = bank_path.name.removesuffix(".gz").removesuffix(".json")
        out = bank_path.with_name(name + ".png")
    typer.echo(str(plot_bank(bank, out, budget)))

"""``o2o experiment CONFIG.toml``: datasets, pools, curve banks, tables and a results page."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from o2o_select.cli import app
from o2o_select.cli.options import QuietOpt
from o2o_select.core.errors import O2OError


def _only(values: list[str] | None) -> list[str] | None:
    if not values:
        return None
    return [t.strip() for v in values for t in v.split(",") if t.strip()]


_ConfigArg = Annotated[
    Path,
    typer.Argument(
        metavar="CONFIG.toml",
        help="Experiment config (configs/tiny.toml, small.toml, paper.toml).",
    ),
]
_OutOpt = Annotated[
    Path | None,
    typer.Option("--out", help="Experiment folder (resumable); default runs/<name>."),
]
_PlanOpt = Annotated[
    bool,
    typer.Option(
        "--plan",
        help="Print what exists and what would run, with an estimate of CPU-hours; run nothing.",
    ),
]
_OnlyOpt = Annotated[
    list[str] | None,
    typer.Option("--only", help="Build only these pairs, ENV:KIND or ENV:KIND:SEED (repeatable)."),
]
_WorkersOpt = Annotated[
    int | None,
    typer.Option(help="Parallel tasks (1 = in-process, >1 = local Ray; default: all cores)."),
]
_RayAddressOpt = Annotated[str | None, typer.Option(help="Existing Ray cluster (auto, host:port).")]
_ReportOpt = Annotated[
    Path | None,
    typer.Option(
        "--report",
        help="Results folder (banks, tables, figures, results.md); default OUT/report.",
    ),
]
_ReportOnlyOpt = Annotated[
    bool,
    typer.Option("--report-only", help="Build nothing; report on the banks finished so far."),
]
_UntilOpt = Annotated[
    str | None,
    typer.Option(
        "--until", help="Stop after this stage (dataset, pretrain, ope, sweep, assemble)."
    ),
]
_KeepOpt = Annotated[
    Path | None,
    typer.Option(
        "--keep",
        help="Copy each finished pair's dataset and pretrained pool (safe format, sha256 "
        "manifest) to DIR/<ENV>-<KIND>-s<SEED>/, to attach new OPE later without a rebuild.",
    ),
]
_ListPairsOpt = Annotated[
    bool,
    typer.Option("--list-pairs", help="Print the config's pairs (ENV:KIND:SEED) and exit."),
]


@app.command("experiment")
def experiment_cmd(
    config: _ConfigArg,
    out: _OutOpt = None,
    plan: _PlanOpt = False,
    only: _OnlyOpt = None,
    workers: _WorkersOpt = None,
    ray_address: _RayAddressOpt = None,
    report: _ReportOpt = None,
    report_only: _ReportOnlyOpt = False,
    until: _UntilOpt = None,
    list_pairs: _ListPairsOpt = False,
    keep: _KeepOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """The paper's Section 4 as one resumable pipeline, each stage keyed by its settings."""
    if workers is not None and workers < 1:
        raise O2OError(f"--workers: must be >= 1, got {workers}")
    from o2o_select.experiments.expconfig import load_config
    from o2o_select.experiments.pipeline import (
        build_graph,
        format_plan,
        run_experiment,
        select_pairs,
    )
    from o2o_select.logging import get_logger, verbosity
    from o2o_select.rl.scale import ScaleConfig

    cfg = load_config(config)
    root = out if out is not None else Path("runs") / cfg.name
    pairs = select_pairs(cfg, _only(only))
    if list_pairs:
        typer.echo("\n".join(f"{p.env}:{p.kind}:{p.seed}" for p in pairs))
        return
    scale = ScaleConfig(workers=workers, ray_address=ray_address)
    if plan:
        g = build_graph(cfg, root, pairs, scale)
        typer.echo(format_plan(cfg, g, scale.resolved_workers()))
        return
    from o2o_select.experiments.live_run import lock_run_dir

    root.mkdir(parents=True, exist_ok=True)
    lock_run_dir(root)  # one process per experiment folder (two would race on every stage)
    failed: dict[str, str] = {}
    from o2o_select.experiments.results_page import write_report

    with verbosity(logging.WARNING if quiet else None):
        if not report_only:
            failed = run_experiment(cfg, root, pairs, scale, until=until)
        if keep is not None:
            from o2o_select.experiments.keep import keep_experiment

            kept = keep_experiment(root, cfg, pairs, keep)
            get_logger(__name__).info(
                f"[experiment] kept {len(kept)} of {len(pairs)} pairs in {keep}"
            )
        page = write_report(cfg, root, select_pairs(cfg, None), report or root / "report")
    typer.echo(str(page))
    if failed:
        first = next(iter(failed.items()))
        raise O2OError(
            f"{len(failed)} task(s) failed; first: {first[0]}: {first[1]} "
            "(finished stages are kept; rerun the same command to resume)"
        )

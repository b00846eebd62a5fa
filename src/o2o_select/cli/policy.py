"""``o2o evaluate`` and ``o2o export``: a run's policies, checked independently or exported."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.options import check_out_file
from o2o_select.cli.run import _quiet
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import copy_checked


def evaluate_policy(
    path: Path, env_id: str, episodes: int, seed: int, trust_pickle: bool = False
) -> dict[str, Any]:
    """:func:`o2o_select.rl.evaluate.evaluate_policy_file`, with its trust warning on stderr."""
    from o2o_select.rl.evaluate import evaluate_policy_file

    return evaluate_policy_file(
        path,
        env_id,
        episodes,
        seed,
        warn=lambda m: print(m, file=sys.stderr),
        trust_pickle=trust_pickle,
    )


@app.command("evaluate")
def evaluate_cmd(
    policy: Annotated[
        Path,
        typer.Argument(
            help="A .d3 file (e.g. a run folder's policy.d3), or a safe-format .pt beside "
            "its .json (o2o export's output)."
        ),
    ],
    env: Annotated[
        str,
        typer.Option("--env", help="Gymnasium env id, or a factory path package.module:factory."),
    ],
    episodes: Annotated[int, typer.Option("--episodes", help="Full greedy episodes.")] = 10,
    seed: Annotated[int, typer.Option("--seed")] = 12345,
    trust_pickle: Annotated[
        bool,
        typer.Option(
            "--trust-pickle",
            help="Load a .d3 that has no recorded sha256 (a pickle runs its code: only "
            "files from sources you trust).",
        ),
    ] = False,
) -> None:
    """Evaluate an exported policy independently (simulator check, no budget involved)."""
    _quiet()
    if episodes < 1:
        raise O2OError(f"--episodes must be >= 1, got {episodes}")
    v = evaluate_policy(policy, env, episodes, seed, trust_pickle)
    print(f"{policy}: mean return {v['mean']:.2f} ± {v['sd']:.2f} over {v['episodes']} episodes")
    print(json.dumps(v), file=sys.stderr)


@app.command("export")
def export_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A run folder.")],
    candidate: Annotated[
        str, typer.Option("--candidate", help="Candidate name (see report.json's ope table).")
    ],
    checkpoint: Annotated[
        int, typer.Option("--checkpoint", help="Fine-tuning iterations j (0 = pretrained).")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help="Destination: a .d3 file, "
            "or a .pt file for the safe format (weights .pt + config .json).",
        ),
    ],
    strategy: Annotated[
        str | None,
        typer.Option(
            "--strategy",
            help="Whose fine-tuning (online/<strategy>); default: the run's main strategy.",
        ),
    ] = None,
) -> None:
    """Export any policy pi^i_j a run produced (every fine-tuned state is checkpointed)."""

    if not (run_dir / "config.json").is_file():
        raise O2OError(f"{run_dir}: not a run folder (no config.json)")
    if checkpoint < 0:
        raise O2OError(f"--checkpoint must be >= 0, got {checkpoint}")
    from o2o_select.experiments.live_run import (
        load_run_config,
        run_candidate_names,
        strategy_layout,
    )
    from o2o_select.experiments.offline import CANDIDATES
    from o2o_select.rl.pool.layout import CheckpointLayout

    stored = load_run_config(run_dir)
    names = run_candidate_names(stored, run_dir)
    if strategy is None:
        strategy = stored.online.strategies[0]
    if strategy not in stored.online.strategies:
        raise O2OError(
            f"--strategy {strategy!r}: the run's strategies are "
            f"{', '.join(stored.online.strategies)}"
        )
    if candidate not in names:
        raise O2OError(
            f"--candidate {candidate!r}: the run's candidates are "
            f"{', '.join(names[:8])}{' ...' if len(names) > 8 else ''}"
        )
    files = strategy_layout(run_dir, strategy).candidate(candidate)
    if not files.folder.is_dir():  # never fine-tuned by this strategy: the offline stage's
        files = CheckpointLayout(run_dir / CANDIDATES).candidate(candidate)
        if checkpoint > 0 or not files.folder.is_dir():
            raise O2OError(f"{run_dir}: no candidate {candidate!r} fine-tuned by {strategy!r}")
    if not files.complete(checkpoint):
        raise O2OError(
            f"{run_dir}: {candidate!r} has no complete checkpoint {checkpoint} under {files.folder}"
        )
    src = files.policy(checkpoint)
    check_out_file(out)
    if out.exists():
        raise O2OError(f"{out} exists; not overwriting it")
    if out.suffix == ".pt":  # the safe format: weights + JSON config
        from o2o_select.rl.pool import load_d3, save_safe

        if out.with_suffix(".json").exists():
            raise O2OError(f"{out.with_suffix('.json')} exists; not overwriting it")
        save_safe(load_d3(src, required=True), out)
    else:
        copy_checked(src, out)
    print(f"exported {candidate} checkpoint {checkpoint} ({strategy}) to {out}")

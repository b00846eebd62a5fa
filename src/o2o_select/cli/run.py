"""``o2o run``, ``o2o demo`` and ``o2o evaluate``: the live pipeline."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.options import MaxRootOpt, ModelOpt, PseudoOpt, QuantileOpt, SimulationsOpt
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text, copy_checked

#: Episodes of the demo's independent check of the exported policy.
DEMO_VERIFY_EPISODES = 20


def demo_config() -> Any:
    """The demo: small enough to watch finish on 2 CPU cores, the paper's shape otherwise.

    16 candidates (AWAC, IQL, CalQL, ReBRAC x {default, half} batch x {default,
    half} learning rates) with [64, 64] networks; 5 pseudo-observations,
    AR(2)-ARCH(1), R = 100, 95th percentile; budget 16 iterations' worth of
    1K-transition fine-tuning, compared with OE and FT (the recommended strategy runs
    once, under its alias, when it is one of those).
    """
    from o2o_select.core.strategies import RECOMMENDED
    from o2o_select.experiments.live_run import OnlineConfig, RunConfig
    from o2o_select.experiments.offline import OfflineConfig

    off = OfflineConfig(
        env="Pendulum-v1",
        dataset="medium",
        dataset_size=10_000,
        sac_steps=6_000,
        sac_hidden=(64, 64),
        hidden_units=(64, 64),
        batch_size=64,
        pretrain_steps=1_500,
        ope_steps=1_000,
        fqe_hidden=(64, 64),
    )
    others = tuple(s for s in ("ours", "oe", "ft") if s != RECOMMENDED)
    on = OnlineConfig(
        budget=16_000, strategies=("recommended", *others), finetune_steps=1_000, eval_steps=1_000
    )
    return RunConfig(off, on)


def _ints(text: str | None, what: str) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        vals = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise O2OError(
            f"{what} must be comma-separated integers like 64,64, got {text!r}"
        ) from None
    if not vals or any(v <= 0 for v in vals):
        raise O2OError(f"{what} must be positive integers, got {text!r}")
    return vals


def _strategies(values: list[str] | None) -> tuple[str, ...]:
    out: list[str] = []
    for v in values or ["recommended"]:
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


@app.command("run")
def run_cmd(
    ctx: typer.Context,
    env: Annotated[
        str | None, typer.Option("--env", help="Gymnasium env id (e.g. HopperBulletEnv-v0).")
    ] = None,
    dataset: Annotated[
        str | None,
        typer.Option(
            "--dataset",
            help="Dataset file, or a kind to make: "
            "random, medium, medium-replay, medium-expert, expert.",
        ),
    ] = None,
    budget: Annotated[
        int | None, typer.Option("--budget", help="Online interaction budget N (transitions).")
    ] = None,
    strategy: Annotated[
        list[str] | None,
        typer.Option(
            "--strategy",
            help="recommended (default), ours, ours-explore, ours-repaired, etc, cover, halving, "
            "rucbe, aops, oe, ft or ope; repeat or comma-separate for several "
            "(the first is the main one).",
        ),
    ] = None,
    pool: Annotated[
        str | None,
        typer.Option(
            "--pool", help="Pool file (JSON/TOML); default: the paper's 16-candidate grid."
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Run folder (default runs/<env>-<dataset>-<time>).")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="Continue the run in this folder.")
    ] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    pretrain_steps: Annotated[
        int,
        typer.Option(
            "--pretrain-steps", help="Offline gradient steps per candidate (paper: 200000)."
        ),
    ] = 200_000,
    ope_steps: Annotated[
        int, typer.Option("--ope-steps", help="FQE gradient steps per candidate.")
    ] = 100_000,
    ope_key: Annotated[
        str, typer.Option("--ope-key", help="Ranking estimate: fqe or critic.")
    ] = "fqe",
    finetune_steps: Annotated[
        int,
        typer.Option(
            "--finetune-steps", help="Transitions per fine-tuning iteration (paper: 10000)."
        ),
    ] = 10_000,
    eval_steps: Annotated[
        int, typer.Option("--eval-steps", help="Transitions per evaluation (paper: 10000).")
    ] = 10_000,
    dataset_size: Annotated[
        int, typer.Option("--dataset-size", help="Transitions of a made dataset.")
    ] = 1_000_000,
    sac_steps: Annotated[
        int, typer.Option("--sac-steps", help="Behaviour-SAC steps for a made dataset.")
    ] = 1_000_000,
    sac_hidden: Annotated[
        str, typer.Option("--sac-hidden", help="Behaviour-SAC hidden sizes.")
    ] = "256,256",
    hidden: Annotated[
        str | None,
        typer.Option(
            "--hidden",
            help="Hidden sizes of every candidate network, e.g. 64,64 (default grid only).",
        ),
    ] = None,
    batch_size: Annotated[
        int | None,
        typer.Option(
            "--batch-size", help="Default batch size of the grid (halved in its 'half' settings)."
        ),
    ] = None,
    fqe_hidden: Annotated[str, typer.Option("--fqe-hidden", help="FQE hidden sizes.")] = "256,256",
    model: ModelOpt = "ar2-arch1",
    simulations: SimulationsOpt = 100,
    quantile: QuantileOpt = 95.0,
    pseudo: PseudoOpt = 5,
    max_root: MaxRootOpt = 1.0,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers", help="Parallel per-candidate tasks (1 = no Ray; default all cores)."
        ),
    ] = None,
    ray_address: Annotated[
        str | None, typer.Option("--ray-address", help="Existing Ray cluster (e.g. auto).")
    ] = None,
    gpus_per_task: Annotated[
        float, typer.Option("--gpus-per-task", help="GPUs per task on a cluster.")
    ] = 0.0,
    device: Annotated[
        str | None,
        typer.Option(
            "--device", help="torch device (default cuda:0 with --gpus-per-task, else cpu:0)."
        ),
    ] = None,
) -> None:
    """Offline stage, then the online stage under a budget; writes a run folder."""
    from o2o_select.experiments.live_run import OnlineConfig, RunConfig, prepare_run_dir, run
    from o2o_select.experiments.offline import OfflineConfig

    if resume is None:  # refused before any heavy import: a usage error costs no d3rlpy start-up
        missing = [
            n
            for n, v in (("--env", env), ("--dataset", dataset), ("--budget", budget))
            if v is None
        ]
        if missing:
            raise O2OError(f"missing {', '.join(missing)} (or give --resume DIR)")
    elif out is not None and Path(out) != resume:
        raise O2OError("give either --out or --resume, not both")
    _quiet()
    scale = _scale(workers, ray_address, gpus_per_task, device)
    if resume is not None:
        stored = prepare_run_dir(resume, None, resume=True)
        _check_resume_options(ctx, stored)
        with _resume_hint(resume):
            report = run(stored, resume, scale, resume=True)
        _finish(report, resume)
        return
    if env is None or dataset is None or budget is None:  # pragma: no cover - refused above
        return
    off = OfflineConfig(
        env=env,
        dataset=dataset,
        seed=seed,
        dataset_size=dataset_size,
        sac_steps=sac_steps,
        sac_hidden=_ints(sac_hidden, "--sac-hidden") or (256, 256),
        pool=pool,
        hidden_units=_ints(hidden, "--hidden"),
        batch_size=batch_size,
        pretrain_steps=pretrain_steps,
        ope_steps=ope_steps,
        fqe_hidden=_ints(fqe_hidden, "--fqe-hidden") or (256, 256),
        ope_key=ope_key,
    )
    on = OnlineConfig(
        budget=budget,
        strategies=_strategies(strategy),
        finetune_steps=finetune_steps,
        eval_steps=eval_steps,
        pseudo_observations=pseudo,
        model=model,
        simulations=simulations,
        quantile=quantile,
        max_root=max_root,
    )
    run_dir = out or Path("runs") / f"{env}-{Path(dataset).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    with _resume_hint(run_dir):
        report = run(RunConfig(off, on), run_dir, scale)
    _finish(report, run_dir)


@contextlib.contextmanager
def _resume_hint(run_dir: Path) -> Iterator[None]:
    """On Ctrl-C, say how to continue (the journal keeps everything done so far)."""
    try:
        yield
    except KeyboardInterrupt:
        if (run_dir / "config.json").is_file():
            print(f"\nstopped; continue with: o2o run --resume {run_dir}", file=sys.stderr)
        raise


#: CLI option -> (config section, field) checked against config.json on --resume.
_RESUME_FIELDS = {
    "env": ("offline", "env"),
    "dataset": ("offline", "dataset"),
    "budget": ("online", "budget"),
    "pool": ("offline", "pool"),
    "seed": ("offline", "seed"),
    "pretrain_steps": ("offline", "pretrain_steps"),
    "ope_steps": ("offline", "ope_steps"),
    "ope_key": ("offline", "ope_key"),
    "finetune_steps": ("online", "finetune_steps"),
    "eval_steps": ("online", "eval_steps"),
    "dataset_size": ("offline", "dataset_size"),
    "sac_steps": ("offline", "sac_steps"),
    "batch_size": ("offline", "batch_size"),
    "model": ("online", "model"),
    "simulations": ("online", "simulations"),
    "quantile": ("online", "quantile"),
    "pseudo": ("online", "pseudo_observations"),
    "max_root": ("online", "max_root"),
}


def _given(ctx: typer.Context, name: str) -> bool:
    # By name: typer may vendor its own click, whose enum is not click's.
    src = ctx.get_parameter_source(name)
    return src is not None and src.name == "COMMANDLINE"


def _check_resume_options(ctx: typer.Context, stored: Any) -> None:
    """Options given with --resume must agree with the stored configuration."""
    for opt, (section, name) in _RESUME_FIELDS.items():
        if not _given(ctx, opt):
            continue
        given, have = ctx.params[opt], getattr(getattr(stored, section), name)
        if given != have:
            raise O2OError(
                f"--resume: the run was made with {name}={have!r}, "
                f"not {given!r}; its configuration cannot change"
            )
    if _given(ctx, "strategy"):
        if _strategies(ctx.params["strategy"]) != stored.online.strategies:
            raise O2OError(f"--resume: the run's strategies are {list(stored.online.strategies)}")


@app.command("demo")
def demo_cmd(
    out: Annotated[
        Path | None, typer.Option("--out", help="Run folder (default runs/demo-<time>).")
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", help="Parallel per-candidate tasks (default all cores)."),
    ] = None,
) -> None:
    """A small end-to-end run (Pendulum-v1, 16 tiny candidates): ours vs OE and FT."""
    from o2o_select.experiments.live_run import run

    t0 = time.perf_counter()
    _quiet()
    cfg = demo_config()
    scale = _scale(workers, None, 0.0)
    machine = demo_machine(scale)
    print(
        f"machine: {machine['cpus']} CPUs, {machine['workers']} parallel tasks, "
        f"{machine['torch_threads']} torch thread(s) per task; "
        + ", ".join(f"{k} {v}" for k, v in machine["versions"].items()),
        flush=True,
    )
    from o2o_select.core.strategies import RECOMMENDED

    print(
        f"recommended = {RECOMMENDED}: the strategy the committed cross-validation on real banks "
        "favours (src/o2o_select/core/strategies/recommended.py)",
        flush=True,
    )
    run_dir = out or Path("runs") / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    with _resume_hint(run_dir):
        report = run(cfg, run_dir, scale)
    _finish(report, run_dir)
    n = DEMO_VERIFY_EPISODES
    print(
        f"\nindependent check of each strategy's pick ({n} fresh greedy episodes each, same seeds; "
        "a simulator check outside the online budget):"
    )
    checks = {}
    for s, r in report["strategies"].items():
        v = evaluate_policy(run_dir / r["policy"], cfg.offline.env, n, seed=12345)
        checks[s] = v
        est = r["selected"]["estimate"]
        est_txt = "no online estimate" if est is None else f"run's estimate {est:.2f}"
        h = next(
            (
                h
                for h in r["history"]
                if h["candidate"] == r["selected"]["candidate"]
                and h["checkpoint"] == r["selected"]["checkpoint"]
                and h.get("sd") is not None
            ),
            None,
        )
        if est is not None and h is not None and h.get("n_episodes"):
            est_txt += (
                f" ± {h['sd'] / h['n_episodes'] ** 0.5:.2f} (s.e., {h['n_episodes']} episodes)"
            )
        print(
            f"  {s:<6} {r['selected']['candidate']} @ {r['selected']['checkpoint']:>2}: "
            f"{v['mean']:9.2f} ± {v['sd'] / max(1, v['episodes']) ** 0.5:6.2f} (s.e.)   [{est_txt}]"
        )
    print(
        "  (a run's estimate is the best of several short noisy evaluations, "
        "so it is biased upward)"
    )
    wall = time.perf_counter() - t0
    print(f"demo wall time: {wall:.0f} s (from the command's start, Python's start-up aside)")
    report["independent_check"] = checks
    report["demo_wall_s"] = wall
    report["machine"] = machine
    atomic_write_text(run_dir / "report.json", json.dumps(report, indent=1, default=str))


def demo_machine(scale: Any) -> dict[str, Any]:
    """What the demo ran on: CPUs, parallel tasks, torch threads per process, versions.

    The demo's outcome is deterministic for one machine and one set of versions;
    across machines floating-point differences in torch change it (README).
    """
    import os

    import torch

    from o2o_select.cli import versions

    # Ray tasks run with one torch thread each (rl.scale); in-process runs keep torch's default.
    threads = 1 if scale.uses_ray() else torch.get_num_threads()
    return {
        "cpus": os.cpu_count(),
        "workers": scale.resolved_workers(),
        "torch_threads": threads,
        "versions": versions(),
    }


def evaluate_policy(path: Path, env_id: str, episodes: int, seed: int) -> dict[str, Any]:
    """:func:`o2o_select.rl.evaluate.evaluate_policy_file`, with its trust warning on stderr."""
    from o2o_select.rl.evaluate import evaluate_policy_file

    return evaluate_policy_file(
        path, env_id, episodes, seed, warn=lambda m: print(m, file=sys.stderr)
    )


@app.command("evaluate")
def evaluate_cmd(
    policy: Annotated[Path, typer.Argument(help="A .d3 file (e.g. a run folder's policy.d3).")],
    env: Annotated[str, typer.Option("--env", help="Gymnasium env id.")],
    episodes: Annotated[int, typer.Option("--episodes", help="Full greedy episodes.")] = 10,
    seed: Annotated[int, typer.Option("--seed")] = 12345,
) -> None:
    """Evaluate an exported policy independently (simulator check, no budget involved)."""
    _quiet()
    if episodes < 1:
        raise O2OError(f"--episodes must be >= 1, got {episodes}")
    v = evaluate_policy(policy, env, episodes, seed)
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
    from o2o_select.experiments.live_run import load_run_config, run_candidate_names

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
    cdir = run_dir / "online" / strategy / "candidates" / candidate
    if not cdir.is_dir():
        cdir = run_dir / "candidates" / candidate
        if checkpoint > 0 or not cdir.is_dir():
            raise O2OError(f"{run_dir}: no candidate {candidate!r} fine-tuned by {strategy!r}")
    src = cdir / ("pretrained.d3" if checkpoint == 0 else f"ft_{checkpoint}.d3")
    if not src.is_file() or (checkpoint > 0 and not (cdir / f"ft_{checkpoint}.json").is_file()):
        raise O2OError(
            f"{run_dir}: {candidate!r} has no complete checkpoint {checkpoint} under {cdir}"
        )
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

"""``o2o demo``: a small end-to-end run, then an independent check of each strategy's pick."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.run import _finish, _quiet, _resume_hint, _scale
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.core.jsonutil import dumps_strict

#: Episodes of the demo's independent check of the exported policy.
DEMO_VERIFY_EPISODES = 20


def demo_config() -> Any:
    """The demo: small enough to watch finish on 2 CPU cores, the paper's shape otherwise.

    16 candidates (AWAC, IQL, CalQL, ReBRAC x {default, half} batch x {default,
    half} learning rates) with [64, 64] networks; 5 pseudo-observations,
    AR(2)-ARCH(1), R = 100, 95th percentile; budget 16 iterations' worth of
    1K-transition fine-tuning; the recommended strategy beside ours and FT (run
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
    # The recommended strategy beside the paper's Algorithm 1 and plain fine-tuning (either
    # is left out if it is what `recommended` runs, so that no strategy is run twice).
    others = tuple(s for s in ("ours", "ft") if s != RECOMMENDED)
    on = OnlineConfig(
        budget=16_000, strategies=("recommended", *others), finetune_steps=1_000, eval_steps=1_000
    )
    return RunConfig(off, on)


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
    """A small end-to-end run (Pendulum-v1, 16 tiny candidates): recommended vs ours and FT."""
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
    d = report["strategies"]["recommended"].get("decision")
    if d is not None:
        q = "unknown" if d["quality"] is None else f"{d['quality']:.2f}"
        print(
            f"recommended ({RECOMMENDED}) ran {d['ran']}: dataset quality {q}, threshold "
            f"{d['threshold']}"
        )
    checks = _independent_check(report, run_dir, cfg.offline.env)
    wall = time.perf_counter() - t0
    print(f"demo wall time: {wall:.0f} s (from the command's start, Python's start-up aside)")
    report["independent_check"] = checks
    report["demo_wall_s"] = wall
    report["machine"] = machine
    atomic_write_text(run_dir / "report.json", dumps_strict(report, indent=1, default=str))


def _independent_check(report: dict[str, Any], run_dir: Path, env_id: str) -> dict[str, Any]:
    """Evaluate each strategy's pick on fresh greedy episodes (outside the budget).

    Prints each beside the run's own estimate; returns the results by strategy.
    """
    # Here, not at the top: importing cli.policy registers `evaluate` and `export`, which
    # `o2o --help` lists after `demo` (cli._COMMAND_MODULES).
    from o2o_select.cli.policy import evaluate_policy

    n = DEMO_VERIFY_EPISODES
    print(
        f"\nindependent check of each strategy's pick ({n} fresh greedy episodes each, same seeds; "
        "a simulator check outside the online budget):"
    )
    checks = {}
    for s, r in report["strategies"].items():
        v = evaluate_policy(run_dir / r["policy"], env_id, n, seed=12345)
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
    return checks


def demo_machine(scale: Any) -> dict[str, Any]:
    """What the demo ran on: CPUs, parallel tasks, torch threads per process, versions.

    The demo's outcome is deterministic for one machine and one set of versions;
    across machines floating-point differences in torch change it (``benchmarks/RESULTS.md``).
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

"""Throughput of the RL backend against plain d3rlpy doing the same work.

For each algorithm and network size it measures, on this machine:

* pretraining updates/s: ``pool.pretrain`` vs ``algo.fit`` (+ ``save``);
* fine-tuning updates/s (one update per env step): ``LiveArena.finetune`` vs
  ``load_learnable`` + offline-seeded buffer + ``fit_online`` + ``save``;
* evaluation env steps/s: ``LiveArena.evaluate`` vs a hand-written greedy loop;

and prints the ratio ours/plain (1.0 = no overhead).  The dataset is made of
uniform-random rollouts.  Example::

    python benchmarks/bench_rl.py --pretrain-steps 50 --finetune-steps 50 --eval-steps 500
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.rl.datasets import import_d3rlpy

import_d3rlpy()  # quietly: d3rlpy's legacy gym import prints a banner

from o2o_select.core.ledger import BudgetLedger
from o2o_select.rl.envs import make_env
from o2o_select.rl.live import LiveArena
from o2o_select.rl.pool import (
    CandidateSpec,
    build_algo,
    env_action_bounds,
    pretrain,
    quiet_d3rlpy,
    spec_config,
)

SIZES = {"default": {}, "tiny": {"hidden_units": [64, 64], "batch_size": 64}}


def random_dataset(env_id: str, n: int, seed: int) -> Any:
    """``n`` uniform-random transitions on ``env_id`` as an ``MDPDataset``."""
    from d3rlpy.dataset import MDPDataset

    env = make_env(env_id, seed)
    obs, _ = env.reset(seed=seed)
    cols: dict[str, list[Any]] = {"o": [], "a": [], "r": [], "t": [], "to": []}
    for k in range(n):
        a = env.action_space.sample()
        nxt, r, term, trunc, _ = env.step(a)
        trunc = bool(trunc or k == n - 1)
        cols["o"].append(np.asarray(obs, np.float32))
        cols["a"].append(np.asarray(a, np.float32))
        cols["r"].append(float(r))
        cols["t"].append(float(term))
        cols["to"].append(float(trunc and not term))
        obs = env.reset()[0] if (term or trunc) else nxt
    env.close()
    return MDPDataset(
        np.stack(cols["o"]),
        np.stack(cols["a"]),
        np.asarray(cols["r"], np.float32),
        np.asarray(cols["t"], np.float32),
        np.asarray(cols["to"], np.float32),
    )


def plain_pretrain(
    spec: CandidateSpec, ds: Any, n: int, path: Path, seed: int, bounds: Any
) -> None:
    import d3rlpy
    from d3rlpy.logging import NoopAdapterFactory

    d3rlpy.seed(seed)
    algo = spec_config(spec, bounds).create(device="cpu:0")
    algo.fit(
        ds, n_steps=n, n_steps_per_epoch=n, logger_adapter=NoopAdapterFactory(), show_progress=False
    )
    algo.save(str(path))


def plain_finetune(ckpt: Path, ds: Any, env: Any, n: int, out: Path, explore: bool) -> Any:
    import d3rlpy
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer
    from d3rlpy.logging import NoopAdapterFactory

    algo = d3rlpy.load_learnable(str(ckpt), device="cpu:0")
    buf = ReplayBuffer(InfiniteBuffer(), episodes=ds.episodes)
    algo.fit_online(
        env,
        buffer=buf,
        explorer=d3rlpy.algos.NormalNoise(std=0.1) if explore else None,
        n_steps=n,
        n_steps_per_epoch=n,
        random_steps=0,
        update_start_step=0,
        logger_adapter=NoopAdapterFactory(),
        show_progress=False,
    )
    algo.save(str(out))
    return algo


def plain_evaluate(algo: Any, env: Any, n: int, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    ret, rets = 0.0, []
    for _ in range(n):
        obs, r, term, trunc, _ = env.step(algo.predict(np.asarray(obs, np.float32)[None])[0])
        ret += float(r)
        if term or trunc:
            rets.append(ret)
            ret = 0.0
            obs, _ = env.reset()
    return float(np.mean(rets)) if rets else ret


def timed(fn: Any, *args: Any, **kwargs: Any) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="HopperBulletEnv-v0")
    ap.add_argument("--algos", default="AWAC,IQL,CalQL,ReBRAC")
    ap.add_argument("--sizes", default="default,tiny", help="comma list of: " + ",".join(SIZES))
    ap.add_argument("--dataset-steps", type=int, default=5000)
    ap.add_argument("--pretrain-steps", type=int, default=200)
    ap.add_argument("--finetune-steps", type=int, default=200)
    ap.add_argument("--eval-steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    quiet_d3rlpy()
    import torch

    t_ds, ds = timed(random_dataset, args.env, args.dataset_steps, args.seed)
    probe = make_env(args.env, args.seed)
    bounds = env_action_bounds(probe)
    # warm torch up once so the first measured algorithm is not penalised
    w = build_algo(CandidateSpec("w", "IQL", SIZES["tiny"]), ds, seed=0)
    w.update(ds.sample_transition_batch(64))
    print(
        f"# {args.env}: {ds.transition_count} random transitions in {t_ds:.1f}s; "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs"
    )
    print(f"{'algo':8} {'size':8} {'measure':22} {'ours/s':>10} {'plain/s':>10} {'ratio':>6}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_rl_"))
    try:
        for size in args.sizes.split(","):
            for algo_name in args.algos.split(","):
                spec = CandidateSpec(f"{algo_name}-{size}", algo_name, dict(SIZES[size]))
                rows = []
                # pretraining: plain first, then ours (same seed, same work plus bookkeeping)
                tp, _ = timed(
                    plain_pretrain,
                    spec,
                    ds,
                    args.pretrain_steps,
                    tmp / "plain.d3",
                    args.seed,
                    bounds,
                )
                to, _ = timed(
                    pretrain, spec, ds, args.pretrain_steps, tmp, args.seed, action_bounds=bounds
                )
                rows.append(
                    ("pretrain updates", args.pretrain_steps / to, args.pretrain_steps / tp)
                )
                arena = LiveArena(
                    [spec],
                    ds,
                    args.env,
                    tmp,
                    finetune_steps=args.finetune_steps,
                    eval_steps=args.eval_steps,
                    ledger=BudgetLedger(10**9),
                    seed=args.seed,
                    ope=[0.0],
                    max_loaded=1,
                )
                explore = arena.needs_explorer(0)
                arena._loaded.clear()  # time the load from disk, as plain does
                env = make_env(args.env, args.seed)
                ckpt = tmp / spec.name / "pretrained.d3"
                tp, palgo = timed(
                    plain_finetune, ckpt, ds, env, args.finetune_steps, tmp / "plain_ft.d3", explore
                )
                to, _ = timed(arena.finetune, 0)
                rows.append(
                    ("finetune updates", args.finetune_steps / to, args.finetune_steps / tp)
                )
                tp, _ = timed(plain_evaluate, palgo, env, args.eval_steps, args.seed)
                to, _ = timed(arena.evaluate, 0)
                rows.append(("evaluate env steps", args.eval_steps / to, args.eval_steps / tp))
                arena.close()
                env.close()
                for what, ours, plain in rows:
                    print(
                        f"{algo_name:8} {size:8} {what:22} "
                        f"{ours:10.1f} {plain:10.1f} {ours / plain:6.2f}"
                    )
                sys.stdout.flush()
                shutil.rmtree(tmp / spec.name, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

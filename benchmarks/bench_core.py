"""Benchmark the decision core; prints its figures.

1. One decision of ``ours`` (AR(2)-ARCH(1) fit + R=100 simulated paths + UCB)
   on a 30-point value series: median milliseconds over many decisions.
2. Replaying 5 strategies x 4 seeds x 16 synthetic banks at budgets 160K and
   320K: wall seconds with ``--workers`` processes (default: all cores).

Run: ``python benchmarks/bench_core.py [--decisions 200] [--workers 2]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from o2o_select.core.bank import write_bank
from o2o_select.core.forecast import Forecaster
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.replay import ReplaySpec, replay_runs

ENVS = ("SynthHopper-v0", "SynthHalfCheetah-v0", "SynthWalker2D-v0", "SynthAnt-v0")
DATASETS = ("random", "medium-replay", "medium", "medium-expert")


def bench_decision(n: int, seed: int = 0) -> list[float]:
    rng = np.random.default_rng(seed)
    f = Forecaster()
    times = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(n):
            # 5 pseudo-observations + 25 estimates of a noisy, slowly rising curve
            y = np.r_[np.full(5, 500.0), 500 + np.cumsum(rng.normal(3, 40, 25))]
            t = time.perf_counter()
            f.ucb(y, 8, rng)
            times.append(time.perf_counter() - t)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=200)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args()

    t = bench_decision(args.decisions)
    print(
        "ours decision (30-point series, R=100, horizon 8): "
        f"median {1e3 * statistics.median(t):.2f} ms, "
        f"p90 {1e3 * np.percentile(t, 90):.2f} ms over {len(t)} decisions"
    )

    with tempfile.TemporaryDirectory() as d:
        paths = []
        for env in ENVS:
            for ds in DATASETS:
                p = Path(d) / f"{env}-{ds}-s0.json.gz"
                write_bank(synth_bank(env=env, dataset=ds, seed=0), p)
                paths.append(str(p))
        spec = ReplaySpec(budgets=(160_000, 320_000), seeds=tuple(range(args.seeds)))
        t0 = time.perf_counter()
        recs = replay_runs(paths, spec, workers=args.workers)
        wall = time.perf_counter() - t0
    runs = len(recs)
    print(
        f"replay 5 strategies x {args.seeds} seeds x {len(paths)} banks x 2 budgets = {runs} runs: "
        f"{wall:.1f} s with {args.workers} workers"
    )
    over = [r for r in recs if r.spent is None or r.spent > r.budget]
    print(f"records over budget: {len(over)}")


if __name__ == "__main__":
    main()

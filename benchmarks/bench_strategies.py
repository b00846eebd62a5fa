"""Decision latency of every selection strategy; prints its figures.

One *decision* is one ask/tell round of the strategy (choosing the next
action and digesting its outcome; the arena's replay work is excluded).
Measured on synthetic banks of K = 16 and K = 256 candidates (J = 32,
budget = 16 iterations of fine-tune + evaluate), over ``--runs`` replays.
Targets for the recommended strategy: median below 5 ms (K = 16) and 1 s (K = 256).

Run: ``python benchmarks/bench_strategies.py [--runs 5] [--strategies recommended ours ...]``
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings

import numpy as np

from o2o_select.core.bank import BankArena
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import RECOMMENDED, STRATEGIES, make_strategy, problem_for
from o2o_select.core.strategies.base import FineTune, FineTuned
from o2o_select.core.synth import synth_bank


def decisions(name: str, k: int, runs: int) -> list[float]:
    """Seconds per ask/tell round of ``name`` on a K-candidate bank."""
    out: list[float] = []
    for run in range(runs):
        bank = synth_bank(
            seed=run,
            n_candidates=k,
            n_checkpoints=33,
            finetune_steps=1000,
            eval_steps=1000,
            episodes_per_checkpoint=8,
            episode_length=250,
        )
        if STRATEGIES[name].needs:
            rng = np.random.default_rng(run)
            for c in bank.candidates:
                c.extra["probe_actions"] = rng.normal(size=(256, 3)).tolist()
        arena = BankArena(bank, BudgetLedger(32_000), np.random.default_rng(run))
        s = make_strategy(name)
        s.start(problem_for(arena), np.random.default_rng(run))
        while True:
            t0 = time.perf_counter()
            action = s.ask(arena.ledger.remaining)
            t_ask = time.perf_counter() - t0
            if action is None:
                break
            if isinstance(action, FineTune):
                j = arena.finetune(action.candidate)
                outcome = FineTuned(action.candidate, j, arena.train_returns(action.candidate, j))
            else:
                outcome = arena.evaluate(action.candidate, action.steps)
            t0 = time.perf_counter()
            s.tell(action, outcome)
            out.append(t_ask + time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument(
        "--strategies",
        nargs="+",
        default=[
            "recommended",
            "ours",
            "ours-repaired",
            "etc",
            "cover",
            "halving",
            "rucbe",
            "aops",
            "oe",
            "ft",
        ],
    )
    a = ap.parse_args()
    print(
        f"# python benchmarks/bench_strategies.py --runs {a.runs}  "
        f"({platform.processor() or platform.machine()}, "
        f"recommended = {RECOMMENDED})"
    )
    print(
        f"{'strategy':<15} {'K':>4} {'decisions':>9} {'median ms':>10} {'p90 ms':>9} {'max ms':>9}"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in a.strategies:
            for k in (16, 256):
                t = decisions(name, k, a.runs)
                p90 = float(np.percentile(t, 90)) if t else float("nan")
                med = statistics.median(t) if t else float("nan")
                mx = max(t) if t else float("nan")
                print(
                    f"{name:<15} {k:>4} {len(t):>9} "
                    f"{1000 * med:>10.3f} {1000 * p90:>9.3f} {1000 * mx:>9.3f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()

"""Replay every strategy (and forecast-model ablations) on synthetic curve banks.

Makes the 16 (env x dataset) synthetic banks for ``--bank-seeds`` seeds (the
paper's 4 training seeds), then prints, for budgets 160K and 320K:

1. the paper's table for ope / best / oe / ft / ours, plus ``ours-explore``
   (Algorithm 1 monitored by exploration rollouts, no separate evaluations);
2. the overall average of ``ours`` under other forecast models.

Synthetic banks reproduce the *shapes* of the paper's Figure 2, not its
numbers.  Run: ``python benchmarks/replay_synth.py [--bank-seeds 4] [--seeds 4]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from o2o_select.core.bank import write_bank
from o2o_select.core.forecast import forecaster_from_name
from o2o_select.core.strategies import OursConfig
from o2o_select.core.synth import SYNTH_DATASETS, SYNTH_ENVS, synth_bank
from o2o_select.experiments.replay import ReplaySpec, replay_runs
from o2o_select.experiments.tables import format_table, table_rows

BUDGETS = (160_000, 320_000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bank-seeds", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=4, help="replay seeds per bank")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        paths = []
        for env in SYNTH_ENVS:
            for ds in SYNTH_DATASETS:
                for s in range(args.bank_seeds):
                    p = Path(d) / f"{env}-{ds}-s{s}.json.gz"
                    write_bank(synth_bank(env=env, dataset=ds, seed=s), p)
                    paths.append(str(p))
        seeds = tuple(range(args.seeds))
        t0 = time.perf_counter()
        spec = ReplaySpec(
            budgets=BUDGETS,
            seeds=seeds,
            strategies=("ope", "best", "oe", "ft", "ours", "ours-explore"),
        )
        recs = replay_runs(paths, spec, workers=args.workers)
        print(
            f"# {len(paths)} banks x {len(seeds)} replay seeds, {len(recs)} runs, "
            f"{time.perf_counter() - t0:.0f} s\n"
        )
        for b in BUDGETS:
            print(format_table(recs, b, "markdown"))
            print()
        print("## Forecast-model ablation of `ours` (overall average, mean ± mean s.d.)\n")
        print("| model | " + " | ".join(f"N = {b:,}" for b in BUDGETS) + " |")
        print("|---|" + "---|" * len(BUDGETS))
        for name, kw in (
            ("ar2-arch1 (paper)", {}),
            ("ar2-arch1, no explosive guard", {"max_root": float("inf")}),
            ("ar2-const", {}),
            ("ar2-garch11", {}),
            ("ar1-arch1", {}),
            ("ar0-const", {}),
        ):
            model = name.split(" ")[0].rstrip(",")
            cfg = OursConfig(forecaster=forecaster_from_name(model, **kw))
            r = replay_runs(
                paths,
                ReplaySpec(budgets=BUDGETS, seeds=seeds, strategies=("ours",), ours=cfg),
                workers=args.workers,
            )
            cells = []
            for b in BUDGETS:
                _, rows = table_rows(r, b)
                m, sd = rows[-1]["cells"]["ours"]
                cells.append(f"{m:.1f} ± {sd:.1f}")
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

"""How far replays move on another machine: this machine's replays against kept records.

    python benchmarks/replay_drift.py [--records benchmarks/results/strategy-cv/records-all.json.gz]
        [--strategies ours ours-explore gate/threshold=0.1 oe ft cover/...]
        [--out benchmarks/results/replay-drift.md]

A replay is a deterministic function of the bank, the seed and the code, but the
forecasting strategies (``ours`` and those built on it) fit arch's AR-ARCH models by
maximum likelihood, and the optimiser's path depends on the last digits of BLAS and SIMD
arithmetic, which differ between CPUs and thread counts.  A near-tie between two
candidates' UCBs can then go the other way.  This script replays the kept records' banks
here and reports, per strategy, how many replays chose differently and what that does to
the normalised score.  Strategies that fit nothing (``oe``, ``ft``, ``cover``) are the
control: they must not move at all.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from pathlib import Path

import numpy as np

from o2o_select.cli import cpu_name
from o2o_select.core.errors import O2OError
from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.replay import ReplaySpec, replay_runs
from o2o_select.experiments.strategy_cv import variants

DEFAULT = (
    "ours",
    "ours-explore",
    "gate/threshold=0.1",
    "oe",
    "ft",
    "cover/shortlist=0,min_commit=4,check_every=4,lcb=0.0",
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--records", type=Path, default=Path("benchmarks/results/strategy-cv/records-all.json.gz")
    )
    ap.add_argument("--strategies", nargs="+", default=list(DEFAULT))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/replay-drift.md"))
    args = ap.parse_args(argv)
    try:
        doc = json.loads(gzip.decompress(args.records.read_bytes()))
        banks = doc["banks"]
    except (OSError, ValueError, KeyError) as e:
        print(f"{args.records}: not a strategy-CV record file ({e})", file=sys.stderr)
        return 2
    var = variants()
    unknown = [s for s in args.strategies if s not in var and "/" in s]
    if unknown:
        print(f"--strategies: unknown variant {unknown[0]!r}", file=sys.stderr)
        return 2
    spec_var = {s: var[s] for s in args.strategies if s in var}
    rows: dict[str, list[tuple[bool, float]]] = {s: [] for s in args.strategies}
    t0 = time.perf_counter()
    for i, entry in enumerate(banks.values(), 1):
        path = entry["path"]
        try:
            kept = [ReplayRecord.from_dict(r, f"{args.records}: {path}") for r in entry["records"]]
        except O2OError as e:
            print(e, file=sys.stderr)
            return 2
        old = {(r.strategy, r.seed, r.budget): r for r in kept if r.strategy in rows}
        budgets = tuple(sorted({k[2] for k in old}))
        seeds = tuple(sorted({k[1] for k in old}))
        spec = ReplaySpec(
            budgets=budgets, seeds=seeds, strategies=tuple(args.strategies), variants=spec_var
        )
        for r in replay_runs([path], spec, workers=1):
            o = old[(r.strategy, r.seed, r.budget)]
            moved = o.selected != r.selected or o.spent != r.spent
            rows[r.strategy].append((moved, float(r.score) - float(o.score)))
        print(
            f"[drift] {i}/{len(banks)} {Path(path).name} ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
        )
    lines = [
        "# Replay drift across machines",
        "",
        f"`python benchmarks/replay_drift.py` on {cpu_name()}, against `{args.records}` "
        f"({len(banks)} banks; budgets and seeds as recorded there). Δ: this machine's "
        "normalised score minus the recorded one, per replay; the suite-mean Δ is the mean "
        "over all replays of a strategy (95 % interval: 1.96 s.e.).",
        "",
        "| strategy | replays | decisions moved | mean Δ (95 % CI) | max abs Δ |",
        "|---|---|---|---|---|",
    ]
    for s, got in rows.items():
        moved = sum(m for m, _ in got)
        d = np.array([x for _, x in got]) if got else np.zeros(1)
        se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
        lines.append(
            f"| {s} | {len(got)} | {moved} ({100 * moved / max(len(got), 1):.1f} %) | "
            f"{d.mean():+.2f} ({d.mean() - 1.96 * se:+.2f}, {d.mean() + 1.96 * se:+.2f}) | "
            f"{np.abs(d).max():.1f} |"
        )
    lines += ["", f"Replayed in {time.perf_counter() - t0:.0f} s.", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

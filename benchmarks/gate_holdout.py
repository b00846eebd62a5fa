"""The out-of-sample test of the dataset-quality gate as fitted at commit d6842df.

    python benchmarks/gate_holdout.py [--seeds 10] [--out benchmarks/results/gate-holdout]

``recommended`` became the gate with threshold 0.25 at d6842df, fitted by the
strategy CV on nine real banks (``FIT_BANKS``).  This replays that exact setting
(pinned here, so a later refit of ``recommended`` does not move the test) beside
OE, FT and Algorithm 1 on every committed small-suite bank the fit did not see,
at J/2 and J, and writes an rliable-style comparison (``report.md``,
``compare.json``: IQM, bootstrap CIs over seeds within banks, probability of
improvement over OE and FT) plus ``holdout.md`` (per bank: quality, the gate's
arm, and the four scores).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from o2o_select.core.bank import load_bank
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.core.strategies import GateConfig, dataset_quality
from o2o_select.experiments.compare import compare_report
from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.replay import ReplaySpec, replay_runs

#: The banks the strategy CV fitted ``recommended`` on (``cv.json`` at d6842df).
FIT_BANKS = frozenset(
    {
        "HalfCheetahBulletEnv-v0-medium-expert-s0.json.gz",
        "HalfCheetahBulletEnv-v0-medium-s0.json.gz",
        "HopperBulletEnv-v0-medium-expert-s0.json.gz",
        "HopperBulletEnv-v0-medium-replay-s0.json.gz",
        "HopperBulletEnv-v0-medium-s0.json.gz",
        "HopperBulletEnv-v0-random-s0.json.gz",
        "Pendulum-v1-medium-s0.json.gz",
        "Walker2DBulletEnv-v0-medium-expert-s0.json.gz",
        "Walker2DBulletEnv-v0-medium-s0.json.gz",
    }
)
#: The fitted setting, as it was.
FITTED = GateConfig(threshold=0.25, below="ft", above="oe")
LABEL = "gate@d6842df"
STRATEGIES = ("oe", "ft", "ours", LABEL)


def held_out(folder: Path) -> list[Path]:
    """The committed banks under ``folder`` that the fit did not see."""
    return sorted(p for p in folder.glob("*.json.gz") if p.name not in FIT_BANKS)


def per_bank_table(records: list[ReplayRecord], banks: list[Path]) -> str:
    """Per bank and budget: quality, the gate's arm, and each strategy's mean score."""
    score: dict[tuple[str, int, str], list[float]] = defaultdict(list)
    for r in records:
        score[(Path(r.bank).name, int(r.budget), r.strategy)].append(float(r.score))
    head = "| bank | quality | gate runs | budget | " + " | ".join(STRATEGIES) + " |"
    lines = [head, "|" + "---|" * (4 + len(STRATEGIES))]
    for p in banks:
        b = load_bank(p)
        q = dataset_quality(b.behavior_value, b.random_value)
        arm = FITTED.above if q >= FITTED.threshold else FITTED.below
        for budget in sorted({k[1] for k in score if k[0] == p.name}):
            cells = [f"{np.mean(score[(p.name, budget, s)]):.1f}" for s in STRATEGIES]
            lines.append(
                f"| {p.name.removesuffix('.json.gz')} | {q:.2f} | {arm} | {budget:,} | "
                + " | ".join(cells)
                + " |"
            )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--banks", default="benchmarks/suite-small/banks")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/gate-holdout")
    a = ap.parse_args()
    banks = held_out(Path(a.banks))
    if not banks:
        print(f"gate_holdout: every bank under {a.banks} was in the fit; none held out")
        return 1
    first = load_bank(banks[0])
    j = first.n_checkpoints - 1
    budgets = ((j // 2) * first.finetune_steps, j * first.finetune_steps)
    spec = ReplaySpec(
        budgets=budgets,
        seeds=tuple(range(a.seeds)),
        strategies=STRATEGIES,
        variants={LABEL: ("gate", FITTED)},
    )
    records = replay_runs([str(p) for p in banks], spec)
    out = Path(a.out)
    compare_report(
        records,
        out,
        baselines=("oe", "ft"),
        budgets=budgets,
        command="python benchmarks/gate_holdout.py " + " ".join(sys.argv[1:]),
    )
    atomic_write_text(
        out / "holdout.md",
        f"# The gate as fitted at d6842df ({FITTED}) on {len(banks)} held-out banks\n\n"
        f"Mean normalised score over {a.seeds} replay seeds.\n\n"
        + per_bank_table(records, banks)
        + "\n",
    )
    print(f"gate_holdout: {len(banks)} held-out banks -> {out}/report.md, {out}/holdout.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Which strategy wins on real banks, with settings chosen by leave-one-env-out cross-validation.

    python benchmarks/strategy_cv.py BANK... [--seeds 10] [--out benchmarks/results/strategy-cv]

Each bank is replayed at the paper's two budget ratios: J/2 and J fine-tuning
iterations' worth (8 and 16 iterations of fine-tune + evaluate when both cost
the same), with ``--seeds`` replay seeds.  Every variant of every family in
``o2o_select.experiments.strategy_cv.GRIDS`` is replayed; a family's score on
an env uses the setting chosen on the other envs' banks (``auto`` chooses the
family too).  Writes ``cv.md`` and ``cv.json``.  The replays are kept in
``records-all.json.gz`` and a bank's are reused while its file, the settings
and the code are unchanged (``--fresh`` replays all).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from o2o_select.core.bank import load_bank
from o2o_select.core.errors import O2OError
from o2o_select.experiments.records import ReplayRecord, records_to_json
from o2o_select.experiments.replay import ReplaySpec, replay_cached
from o2o_select.experiments.strategy_cv import (
    FIXED,
    GRIDS,
    config_of,
    fit_all,
    leave_one_env_out,
    variants,
)

LABEL = {
    "oe": "OE",
    "ft": "FT",
    "ours": "Ours",
    "ours-explore": "Ours-X",
    "etc": "ETC (CV)",
    "cover": "Cover (CV)",
    "halving": "SH (CV)",
    "rucbe": "R-UCBE (CV)",
    "aops": "A-OPS (CV)",
    "ours-repaired": "Ours-R (CV)",
    "gate": "Gate (CV)",
    "auto": "auto (CV)",
}


def budgets_of(path: str) -> tuple[int, int]:
    b = load_bank(path)
    j = b.n_checkpoints - 1
    return (j // 2) * b.finetune_steps, j * b.finetune_steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("banks", nargs="+")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/strategy-cv")
    ap.add_argument("--workers", type=int, default=None, help="Replay processes (default: cores).")
    ap.add_argument(
        "--fresh",
        action="store_true",
        help="Replay every bank, even those whose replays OUT/records-all.json.gz holds.",
    )
    a = ap.parse_args(argv)
    # Checked before any replay: leave-one-env-out has nothing to hold out with one env.
    envs_given = sorted({load_bank(p).env for p in a.banks})
    if len(envs_given) < 2:
        raise O2OError(f"banks: leave-one-env-out needs banks of at least 2 envs, got {envs_given}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[int, int], list[str]] = defaultdict(list)
    for p in a.banks:
        groups[budgets_of(p)].append(p)
    probes = all("probe_actions" in c.extra for p in a.banks for c in load_bank(p).candidates)
    fams = [f for f in GRIDS if probes or f != "aops"]
    var = variants(fams)
    labels = (*FIXED, *var)
    t0 = time.perf_counter()
    jobs = [
        (
            ReplaySpec(
                budgets=budgets, seeds=tuple(range(a.seeds)), strategies=labels, variants=var
            ),
            paths,
        )
        for budgets, paths in groups.items()
    ]
    done = [0]

    def progress(path: str) -> None:
        done[0] += 1
        print(
            f"[strategy-cv] {done[0]} banks replayed ({time.perf_counter() - t0:.0f} s): {path}",
            file=sys.stderr,
            flush=True,
        )

    print(
        f"[strategy-cv] {len(a.banks)} banks x {len(labels)} strategies and settings x 2 budgets "
        f"x {a.seeds} seeds (banks replayed before with the same code and settings are reused)",
        file=sys.stderr,
        flush=True,
    )
    # Kept between runs: only new or changed banks (or changed code) are replayed.
    runs = replay_cached(
        jobs, out / "records-all.json.gz", fresh=a.fresh, workers=a.workers, progress=progress
    )
    records: list[ReplayRecord] = []
    for run, (spec, _) in zip(runs, [(s, p) for s, ps in jobs for p in ps], strict=True):
        for r in run.records:
            tier = "low" if r.budget == spec.budgets[0] else "high"
            records.append(dataclasses.replace(r, tier=tier))
    wall = sum(r.wall_s for r in runs)
    print(
        f"[strategy-cv] {sum(not r.reused for r in runs)} banks replayed, "
        f"{sum(r.reused for r in runs)} reused",
        file=sys.stderr,
        flush=True,
    )
    bank_env = {r.bank: r.env for r in records}
    per_tier = {}
    for tier in ("low", "high", "both"):
        recs = [r for r in records if tier == "both" or r.tier == tier]
        acc: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        for r in recs:
            acc[r.strategy][r.bank].append(float(r.score))
        per_tier[tier] = {s: {b: float(np.mean(v)) for b, v in by.items()} for s, by in acc.items()}
    # Settings are chosen on both budgets together (one setting per strategy), scored per tier.
    cv = leave_one_env_out(per_tier["both"], bank_env)
    COLUMNS = ("oe", "ft", "ours", "ours-explore", *fams, "auto")
    banks = sorted(bank_env)
    envs = sorted(set(bank_env.values()))

    def cell(col: str, tier: str, bank: str) -> float:
        if col in FIXED:
            return per_tier[tier][col][bank]
        return per_tier[tier][cv[col]["chosen"][bank_env[bank]]][bank]

    lines = [
        f"# Strategies on real banks, settings by leave-one-env-out CV ({len(banks)} banks, "
        f"{len(envs)} envs, {a.seeds} replay seeds)",
        "",
        f"`python benchmarks/strategy_cv.py {' '.join(a.banks)} --seeds {a.seeds}` "
        f"({len(records)} replays, {wall:.0f} s of replay time summed over banks).",
        "",
        "Cells: normalised score, mean over replay seeds. A CV column's setting for a bank "
        "was chosen on the banks of the *other* envs (both budgets), never on the bank's own env.",
        "",
    ]
    summary = {}
    for tier, name in (
        ("low", "low budget (J/2 fine-tuning iterations' worth)"),
        ("high", "high budget (J)"),
    ):
        lines += [
            f"## {name}",
            "",
            "| bank | " + " | ".join(LABEL.get(c, c) for c in COLUMNS) + " |",
            "|---|" + "---|" * len(COLUMNS),
        ]
        for b in banks:
            lines.append(
                f"| {b} | " + " | ".join(f"{cell(c, tier, b):.1f}" for c in COLUMNS) + " |"
            )
        means = {c: float(np.mean([cell(c, tier, b) for b in banks])) for c in COLUMNS}
        lines.append("| **mean** | " + " | ".join(f"**{means[c]:.1f}**" for c in COLUMNS) + " |")
        summary[tier] = means
        lines.append("")
    lines += [
        "## Settings chosen",
        "",
        "| family | held-out env | chosen setting |",
        "|---|---|---|",
    ]
    for fam in (*fams, "auto"):
        for e in envs:
            lines.append(f"| {fam} | {e} | `{cv[fam]['chosen'][e]}` |")
    fits = {fam: fit_all(per_tier["both"], bank_env, fam) for fam in (*fams, "auto")}
    lines += [
        "",
        "Fitted on every bank (what `recommended` uses; in-sample, not the headline):",
        "",
    ]
    for fam, lab in fits.items():
        ins = float(np.mean([per_tier["both"][lab][b] for b in banks]))
        lines.append(f"- {fam}: `{lab}` (in-sample mean {ins:.1f})")
    best_base = {t: max(summary[t][c] for c in ("oe", "ft", "ours")) for t in ("low", "high")}
    lines += ["", "## Against the target", ""]
    if not probes:
        lines.append("A-OPS is left out: not every bank records probe_actions.\n")
    for fam in (*fams, "auto"):
        gaps = [summary[t][fam] - best_base[t] for t in ("low", "high")]
        worst = min(
            cell(fam, t, b) - max(cell("oe", t, b), cell("ft", t, b))
            for t in ("low", "high")
            for b in banks
        )
        lines.append(
            f"- {fam}: {gaps[0]:+.1f} / {gaps[1]:+.1f} points over the best of OE, FT, Ours "
            f"(low / high; target +10); worst bank {worst:+.1f} against the better of OE and FT "
            "(target > -5)"
        )
    # The cross-validated strategies as replay records: for each bank, the records of the setting
    # chosen on the other envs, relabelled "<family>-cv", beside the baselines; then the
    # rliable-style report (IQM with stratified-bootstrap CIs, probability of improvement).
    cv_records = [r for r in records if r.strategy in FIXED]
    for fam in (*fams, "auto"):
        for r in records:
            if r.strategy == cv[fam]["chosen"][bank_env[r.bank]]:
                cv_records.append(dataclasses.replace(r, strategy=f"{fam}-cv", setting=r.strategy))
    (out / "records-cv.json").write_text(json.dumps(records_to_json(cv_records)) + "\n")
    from o2o_select.experiments.compare import compare_report

    for tier in ("low", "high"):
        tier_recs = [r for r in cv_records if r.tier == tier]
        note = ""
        if len({r.budget for r in tier_recs}) > 1:  # banks of other step sizes: label the tier
            tier_recs = [
                dataclasses.replace(r, budget={"low": 1, "high": 2}[tier]) for r in tier_recs
            ]
            note = "; the budget column is the tier (1 = J/2, 2 = J)"
        compare_report(
            tier_recs,
            out / f"compare-{tier}",
            baselines=("oe", "ft", "ours"),
            seed=0,
            command=f"python benchmarks/strategy_cv.py {' '.join(a.banks)} --seeds {a.seeds} "
            f"({tier} budgets{note})",
        )
    lines += [
        "",
        "IQM with 95% stratified-bootstrap CIs and the probability of improvement over OE, FT "
        "and Ours, for the CV'd strategies: `compare-low/report.md`, `compare-high/report.md`.",
    ]
    (out / "cv.md").write_text("\n".join(lines) + "\n")
    (out / "cv.json").write_text(
        json.dumps(
            {
                "banks": banks,
                "envs": envs,
                "seeds": a.seeds,
                "summary": summary,
                "cv": cv,
                "fitted": {
                    f: {"label": lab, "strategy": config_of(lab)[0], "config": config_of(lab)[1]}
                    for f, lab in fits.items()
                },
                "scores": per_tier,
            },
            indent=1,
        )
        + "\n"
    )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except O2OError as e:  # bad input (a bank, an env count): one line, no traceback
        print(f"strategy_cv: {e}", file=sys.stderr)
        sys.exit(2)

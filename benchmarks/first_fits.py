"""What Algorithm 1 does where its model is unfittable (issue 25), on every committed real bank.

Replays ``ours`` with each ``unfittable`` mode (and ``last`` on the raw, unstandardised
series), next to OPE, Best, OE and FT, on the suite's banks, once per ranking of the pool:
the committed FQE (``ope``), the true pretrained values (``v0``) and ``v0`` degraded to
target rank correlations (``v0@RHO#DRAW``, :mod:`o2o_select.experiments.sensitivity`).
Scores are the project's own (``experiments.replay``, ``tables.table_rows``: the paper's
overall mean of the (env, dataset) cells; ``stats.stratified_bootstrap_ci`` over the cells
for a 95 % CI).  For every ``ours`` mode it also counts, per iteration, how often the UCB
came from something other than the paper's AR(2)-ARCH(1) (the history's ``model``).

Rankings are replayed in the order given; after each one the records and the summary are
rewritten, so a run stopped at ``--stop-after`` seconds keeps every finished ranking.

    python benchmarks/first_fits.py BANK... --out benchmarks/results/first-fits \
        --rankings ope v0 v0@0.4#0 ... --seeds 10 --log first-fits.log
    python benchmarks/first_fits.py --table benchmarks/results/first-fits   # README.md again
"""

from __future__ import annotations

import argparse
import gzip
import json
import shlex
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.experiments.records import ReplayRecord, records_to_json
from o2o_select.experiments.replay import ReplaySpec, replay_runs
from o2o_select.experiments.sensitivity import sensitivity_summary
from o2o_select.experiments.stats import stratified_bootstrap_ci
from o2o_select.experiments.tables import table_rows

BUDGETS = (8000, 16000)
BASELINES = ("ope", "best", "oe", "ft")
#: label -> ForecastSettings of each ``ours`` variant (the paper's constants otherwise).
MODES: dict[str, ForecastSettings] = {
    "ours/legacy": ForecastSettings(unfittable="legacy"),
    "ours/last": ForecastSettings(unfittable="last"),
    "ours/ladder": ForecastSettings(unfittable="ladder"),
    "ours/random-walk": ForecastSettings(unfittable="random-walk"),
    "ours/last-raw": ForecastSettings(unfittable="last", standardize=False),
}
PAPER_MODEL = ForecastSettings().model
#: The modes replayed for rankings outside ``--all-modes-for``: at the paper's constants
#: ``ladder`` and ``random-walk`` decide exactly as ``last`` does (module docstring of
#: ``o2o_select.core.forecast``), which the rankings with every mode confirm.
FEW_MODES = ("ours/legacy", "ours/last", "ours/last-raw")
#: Paired differences reported per ranking: (label, minuend, subtrahend).
DIFFS = (("last − legacy", "ours/last", "ours/legacy"), ("raw − std", "ours/last-raw", "ours/last"))
KEEP = ("bank", "env", "dataset", "strategy", "seed", "budget", "score", "ranking", "ranking_rho")


def slim(r: ReplayRecord) -> ReplayRecord:
    """``r`` with only the fields of :data:`KEEP` (what ``records.json.gz`` keeps)."""
    return ReplayRecord.from_dict({k: v for k, v in r.to_dict().items() if k in KEEP})


def fallback_rates(records: list[ReplayRecord]) -> dict[str, Any]:
    """Per ``ours`` variant and budget: the share of forecasts not by the paper's model.

    Counts the steps that made a forecast (``model`` set); ``models`` tallies what made them.
    """
    out: dict[str, Any] = {}
    for r in records:
        if not r.strategy.startswith("ours/"):
            continue
        d = out.setdefault(r.strategy, {}).setdefault(
            str(r.budget), {"n": defaultdict(int), "other": defaultdict(int), "models": {}}
        )
        for h in r.history or ():
            if h.get("model") is None:
                continue
            other = h["model"] != PAPER_MODEL
            for key, k in (("", str(h["iteration"])), ("c", str(h["checkpoint"]))):
                d["n"][key + k] += 1
                d["other"][key + k] += other
            d["models"][h["model"]] = d["models"].get(h["model"], 0) + 1
    for per_budget in out.values():
        for b, d in per_budget.items():
            its = sorted((k for k in d["n"] if not k.startswith("c")), key=int)
            cps = sorted((k[1:] for k in d["n"] if k.startswith("c")), key=int)
            per_budget[b] = {
                "iterations": [int(k) for k in its],
                "rate": [d["other"][k] / d["n"][k] for k in its],
                "forecasts": [d["n"][k] for k in its],
                "checkpoints": [int(k) for k in cps],
                "rate_by_checkpoint": [d["other"]["c" + k] / d["n"]["c" + k] for k in cps],
                "models": d["models"],
            }
    return out


def overall(records: list[ReplayRecord], budget: int) -> dict[str, dict[str, float]]:
    """The paper's overall mean per strategy, with a 95 % bootstrap CI over the cells."""
    strategies, rows = table_rows(records, budget)
    cells = [r["cells"] for r in rows if r["kind"] == "cell"]
    out = {}
    for s in strategies:
        means = np.array([c[s][0] for c in cells if s in c]).reshape(-1, 1)  # (cells, 1 task)
        point, lo, hi = stratified_bootstrap_ci(means, np.mean, rng=0)
        out[s] = {"mean": rows[-1]["cells"][s][0], "lo": lo, "hi": hi, "cells": means.size}
        if abs(point - out[s]["mean"]) > 1e-9:  # pragma: no cover - the overall is the cells' mean
            raise RuntimeError("overall mean is not the mean of the cells")
    return out


def paired(records: list[ReplayRecord], budget: int) -> dict[str, dict[str, float]]:
    """Each of :data:`DIFFS`: the overall mean of the per-cell differences, 95 % CI over cells."""
    _, rows = table_rows(records, budget)
    cells = [r["cells"] for r in rows if r["kind"] == "cell"]
    out = {}
    for name, a, b in DIFFS:
        d = np.array([c[a][0] - c[b][0] for c in cells if a in c and b in c]).reshape(-1, 1)
        if d.size:
            point, lo, hi = stratified_bootstrap_ci(d, np.mean, rng=0)
            out[name] = {"mean": point, "lo": lo, "hi": hi, "cells": d.size}
    return out


def summarise(records: list[ReplayRecord], wall: float, cpu: float) -> dict[str, Any]:
    """One ranking's overall means per budget, achieved ρ, fallback rates and times."""
    rhos = {r.bank: r.ranking_rho for r in records}
    return {
        "rho": float(np.mean([v for v in rhos.values() if v is not None])),
        "wall_s": wall,
        "cpu_s": cpu,
        "overall": {str(b): overall(records, b) for b in BUDGETS},
        "paired": {str(b): paired(records, b) for b in BUDGETS},
        "fallback": fallback_rates(records),
    }


def _cell(c: dict[str, float]) -> str:
    return f"{c['mean']:.1f} [{c['lo']:.1f}, {c['hi']:.1f}]"


def table(doc: dict[str, Any]) -> str:
    """The markdown page of a summary ``doc``."""
    summ = doc["summary"]
    strategies = [*BASELINES, *MODES]
    lines = [
        "# Algorithm 1 where its model is unfittable (issue 25)",
        "",
        f"Made by `{doc['command']}` ({doc['n_banks']} banks, {doc['seeds']} replay seeds, "
        f"OMP_NUM_THREADS=1, nice -n 19 on a shared 2-core machine; "
        f"{doc.get('cpu_s', doc['wall_s']) / 60:.0f} CPU-minutes, "
        f"{doc['wall_s'] / 60:.0f} wall-minutes). {doc.get('note', '')}",
        "",
        "Paper-style overall mean of normalised scores (mean of the (env, dataset) cells' "
        "means over seeds) at 8K / 16K, with a 95 % bootstrap CI over the cells. `ours/MODE` "
        "is `ours` with `unfittable = MODE` (`last-raw`: `last` fitting the raw series, "
        "`standardize = false`); every other constant is the paper's. Rankings: `ope` = the "
        "committed FQE; `v0` = the true pretrained values; `v0@RHO` = v_0 degraded to "
        "Spearman ρ = RHO (Gaussian-copula noise, achieved ρ within ±0.02 per bank; "
        "`#k` = draw k). ρ: achieved ρ(ranking, v_0), mean over banks.",
        "",
        "The default (`last`) was chosen on principle before these numbers existed (the paper's "
        "described behaviour: a candidate whose first estimate is below v_B gives way; with no "
        "real difference observed there is no spread to estimate), not on these banks; this "
        "page reports it. At the paper's constants (t̲ = 5) `random-walk` and `ladder` decide "
        "as `last` does by construction (no real difference at a candidate's first iteration, "
        "so the random walk's spread is 0; every AR(p) regressor on five equal "
        "pseudo-observations is collinear with the constant, so no smaller rung is fitted), "
        "which the equal columns of the rankings replayed with every mode confirm; the other "
        "rankings replay " + ", ".join(f"`{m}`" for m in FEW_MODES) + ".",
        "",
        "Paired differences (the overall mean of the per-cell differences, 95 % bootstrap CI "
        "over the cells): " + "; ".join(f"{n} = `{a}` − `{b}`" for n, a, b in DIFFS) + ".",
        "",
    ]
    for b in BUDGETS:
        lines += [
            f"## Budget {b:,}",
            "",
            "| ranking | ρ | "
            + " | ".join(strategies)
            + " | "
            + " | ".join(n for n, *_ in DIFFS)
            + " |",
            "|---|---|" + "---|" * (len(strategies) + len(DIFFS)),
        ]
        for ranking, r in summ.items():
            o, pd = r["overall"][str(b)], r.get("paired", {}).get(str(b), {})
            cells = [_cell(o[s]) if s in o else "–" for s in strategies]
            cells += [_cell(pd[n]) if n in pd else "–" for n, *_ in DIFFS]
            lines.append(f"| `{ranking}` | {r['rho']:+.2f} | " + " | ".join(cells) + " |")
        lines.append("")
    levels = doc.get("levels", {}).get("levels", [])
    if any(lv["draws"] > 1 for lv in levels):
        shown = [s for s in (*BASELINES, *FEW_MODES) if s != "best"]
        lines += [
            "## By ρ level, averaged over draws",
            "",
            "The rankings above grouped by level: the mean of the draws' overall means ± their "
            "s.d. (0 with one draw), 8K / 16K.",
            "",
            "| level | ρ | draws | " + " | ".join(shown) + " |",
            "|---|---|---|" + "---|" * len(shown),
        ]
        for lv in levels:
            cells = []
            for s in shown:
                per = [lv["scores"][str(b)].get(s) for b in BUDGETS]
                cells.append(
                    " / ".join(
                        "–" if c is None else f"{c['mean']:.1f} ± {c['sd']:.1f}" for c in per
                    )
                )
            rho = "–" if lv["rho"] is None else f"{lv['rho']:+.2f}"
            lines.append(
                f"| `{lv['ranking']}` | {rho} | {lv['draws']} | " + " | ".join(cells) + " |"
            )
        lines.append("")
    lines += [
        "## Fallback rate per iteration",
        "",
        f"Share of forecasts whose UCB did not come from the paper's {PAPER_MODEL} "
        "(ranking `ope`, budget 16K; iterations with a forecast), and what made them "
        "over all iterations.",
        "",
    ]
    fb = summ.get("ope", next(iter(summ.values())))["fallback"]
    for x, rate_key, what in (
        ("iterations", "rate", "run's iteration (1 = the first fine-tuning of the run)"),
        (
            "checkpoints",
            "rate_by_checkpoint",
            "candidate's own iteration j (its j-th estimate; the series has 5 + j points, "
            "so the paper's model is refused by arch at j = 1 and fitted but not identified "
            "at j = 2)",
        ),
    ):
        ks = sorted({k for v in fb.values() if "16000" in v for k in v["16000"].get(x, [])})
        lines += [
            f"By the {what}:",
            "",
            "| mode | " + " | ".join(str(k) for k in ks) + " | models (all steps) |",
            "|---|" + "---|" * (len(ks) + 1),
        ]
        for mode in MODES:
            if mode not in fb or "16000" not in fb[mode]:
                continue
            d = fb[mode]["16000"]
            rate = dict(zip(d.get(x, []), d.get(rate_key, []), strict=True))
            cells = [f"{rate[k]:.2f}" if k in rate else "–" for k in ks]
            models = ", ".join(
                f"{m} {n}" for m, n in sorted(d["models"].items(), key=lambda x: -x[1])
            )
            lines.append(f"| {mode} | " + " | ".join(cells) + f" | {models} |")
        lines.append("")
    lines += ["", "Time per ranking (all strategies, all banks, one process):", ""]
    lines += [
        f"- `{k}`: {r.get('cpu_s', r['wall_s']):.0f} CPU-s, {r['wall_s']:.0f} wall-s"
        for k, r in summ.items()
    ]
    return "\n".join(lines) + "\n"


def _write(out: Path, doc: dict[str, Any], records: list[ReplayRecord]) -> None:
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    (out / "records.json.gz").write_bytes(
        gzip.compress(json.dumps(records_to_json(records)).encode(), mtime=0)
    )
    (out / "README.md").write_text(table(doc))


def main(argv: list[str] | None = None) -> int:
    """Replay the grid (or, with ``--table``, rewrite the page from its summary)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("banks", nargs="*")
    ap.add_argument("--out", required=False, type=Path)
    ap.add_argument("--rankings", nargs="+", default=["ope", "v0"])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    ap.add_argument(
        "--all-modes-for",
        nargs="*",
        default=["ope", "v0"],
        help="rankings replayed with every mode; the others with " + ", ".join(FEW_MODES),
    )
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument(
        "--stop-after",
        type=float,
        default=float("inf"),
        help="start no new ranking after this many seconds",
    )
    ap.add_argument("--log", type=Path)
    ap.add_argument("--note", default="", help="a sentence for the page (e.g. why these seeds)")
    ap.add_argument("--table", type=Path, help="rewrite DIR/README.md from DIR/summary.json")
    a = ap.parse_args(argv)
    if a.table is not None:
        doc = json.loads((a.table / "summary.json").read_text())
        (a.table / "README.md").write_text(table(doc))
        return 0
    if not a.banks or a.out is None:
        ap.error("give BANK... and --out")
    a.out.mkdir(parents=True, exist_ok=True)
    log = open(a.log, "a") if a.log else sys.stderr  # noqa: SIM115 - closed at exit
    command = shlex.join(["python", "benchmarks/first_fits.py", *(argv or sys.argv[1:])])
    t_start, c_start = time.perf_counter(), time.process_time()
    runs: dict[str, dict[str, Any]] = {}
    kept: list[ReplayRecord] = []
    for ranking in a.rankings:
        if time.perf_counter() - t_start > a.stop_after:
            print(f"stopping before {ranking}: past --stop-after", file=log, flush=True)
            break
        modes = a.modes if ranking in a.all_modes_for else [m for m in a.modes if m in FEW_MODES]
        spec = ReplaySpec(
            budgets=BUDGETS,
            seeds=tuple(range(a.seeds)),
            strategies=(*BASELINES, *modes),
            ope_field=ranking,
            variants={m: ("ours", MODES[m].ours_config()) for m in modes},
        )
        t0, c0 = time.perf_counter(), time.process_time()
        recs = replay_runs(
            a.banks,
            spec,
            workers=1,
            progress=lambda p, r=ranking: print(
                f"{time.strftime('%H:%M:%S')} {r}: {Path(p).name}", file=log, flush=True
            ),
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        runs[ranking] = summarise(recs, wall, cpu)
        kept += [slim(r) for r in recs]
        doc = {
            "format": "o2o-first-fits/1",
            "command": command,
            "n_banks": len(a.banks),
            "banks": [Path(p).name for p in a.banks],
            "seeds": a.seeds,
            "budgets": list(BUDGETS),
            "modes": {m: vars(MODES[m]) for m in MODES},
            "wall_s": time.perf_counter() - t_start,
            "cpu_s": time.process_time() - c_start,
            "note": a.note,
            "summary": runs,
            "levels": sensitivity_summary(kept, BUDGETS),
        }
        _write(a.out, doc, kept)
        print(f"{time.strftime('%H:%M:%S')} done {ranking} in {wall:.0f} s", file=log, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

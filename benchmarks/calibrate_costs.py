"""Fine-tuning and evaluation CPU seconds per step, fitted on a built suite's sweep tasks.

``o2o experiment --plan`` charges a sweep task ``online steps x FIT_ONLINE_S[algo] +
evaluation env steps x EVAL_S`` (:mod:`o2o_select.experiments.costs`).  This script reads
every finished sweep task of a run folder (``banks/*/records/.NAME.done.json``: the task's
``cpu_s`` and ``grad_steps``, one online update per transition; ``NAME.json``: the lengths
of every evaluation episode) and fits those per-step figures by least squares,
``cpu_s = a[algo] * grad_steps + b * eval_steps``, next to the ones the plan uses.  The tasks
ran two at a time on two cores, as a suite build runs them; a task resumed after an
interruption counts only its last attempt's CPU time, so the fit leans slightly low.

    python benchmarks/calibrate_costs.py RUN_DIR --out benchmarks/results/costs-calibration.md
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

from o2o_select.experiments import costs
from o2o_select.experiments.measured import info_seconds, marker_info
from o2o_select.experiments.stages import MARKER


def sweep_tasks(run: Path) -> list[tuple[str, float, int, int]]:
    """``(algo, cpu_s, grad_steps, eval_steps)`` of every timed, finished sweep task in ``run``."""
    out = []
    for done in sorted(run.glob(f"banks/*/records/.*{MARKER}")):
        info = marker_info(done)  # the pipeline's own reader, once per marker
        sec = info_seconds(info)  # untimed markers have no cpu_s
        if not sec.timed:
            continue
        name = done.name[1 : -len(MARKER)]
        grad = int(info["grad_steps"])
        rec = json.loads((done.parent / f"{name}.json").read_text())
        algo = str(rec["settings"]["spec"]["algo"])
        steps = sum(int(x) for c in rec["checkpoints"] for x in c["lengths"])
        out.append((algo, sec.cpu_s, grad, steps))
    return out


def fit(tasks: list[tuple[str, float, int, int]]) -> tuple[dict[str, float], float, float]:
    """Least-squares seconds per online step by algo, per eval step, and the residual s.d."""
    algos = sorted({t[0] for t in tasks})
    x = np.array([[g * (a == b) for b in algos] + [e] for a, _, g, e in tasks], dtype=float)
    y = np.array([t[1] for t in tasks])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ coef
    return dict(zip(algos, coef[:-1].tolist(), strict=True)), float(coef[-1]), float(resid.std())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="an `o2o experiment` run folder")
    ap.add_argument("--out", type=Path, help="write the table here as Markdown")
    args = ap.parse_args(argv)
    tasks = sweep_tasks(args.run)
    if len(tasks) < 8:
        print(f"{args.run}: {len(tasks)} finished sweep tasks, need 8 or more", file=sys.stderr)
        return 2
    per_algo, per_eval, sd = fit(tasks)
    n = {a: sum(t[0] == a for t in tasks) for a in per_algo}
    lines = [
        "# Sweep CPU seconds per step: fitted on a suite build against the plan's figures",
        "",
        f"`python benchmarks/calibrate_costs.py {shlex.quote(str(args.run))}` "
        f"({len(tasks)} sweep tasks; residual s.d. {sd:.1f} CPU-s per task).",
        "",
        "| step | tasks | fitted ms | `costs.py` tiny ms |",
        "|---|---|---|---|",
    ]
    for a, s in per_algo.items():
        plan = costs.FIT_ONLINE_S.get(a, (float("nan"),))[0]
        lines.append(f"| `fit_online` {a} | {n[a]} | {1000 * s:.2f} | {1000 * plan:.2f} |")
    ev, plan_ev = 1000 * per_eval, 1000 * costs.EVAL_S
    lines.append(f"| greedy evaluation | {len(tasks)} | {ev:.3f} | {plan_ev:.3f} |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

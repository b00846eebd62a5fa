"""The paper's table layout (Tables 1 and 2) from replay records.

Rows: environment x dataset, a per-environment *Average* row and an *Overall
Average* row; columns: strategies; cells: mean +- s.d. of normalised scores
over seeds (and over banks sharing an environment and dataset).  As in the
paper, average rows average the row means and the row s.d.s, and the best
mean of each row is bold -- among the strategies that do not use an oracle
(``best`` is a reference, never bolded).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from o2o_select.core import escape
from o2o_select.core.strategies import PAPER_ORDER, STRATEGIES
from o2o_select.experiments.records import ReplayRecord

#: The paper's dataset order; other datasets follow alphabetically.
DATASET_ORDER = ("random", "medium-replay", "medium", "medium-expert", "expert")

LABELS = {
    "ope": "OPE",
    "best": "Best",
    "oe": "OE",
    "ft": "FT",
    "ours": "Ours",
    "etc": "ETC",
    "halving": "SH",
    "rucbe": "R-UCBE",
    "aops": "A-OPS",
    "ours-repaired": "Ours-R",
    "recommended": "Rec.",
    "ours-explore": "Ours-X",
}


def mean_sd(xs: Sequence[float]) -> tuple[float, float]:
    """Mean and population s.d. (ddof=0) of ``xs``."""
    a = np.asarray(xs, dtype=float)
    return float(a.mean()), float(a.std())


def _dataset_key(d: str) -> tuple[int, str]:
    return (DATASET_ORDER.index(d) if d in DATASET_ORDER else len(DATASET_ORDER), d)


def table_rows(
    records: Sequence[ReplayRecord], budget: int
) -> tuple[list[str], list[dict[str, Any]]]:
    """Aggregate records of one budget into rows.

    Returns ``(strategies, rows)``; each row has ``env``, ``dataset`` (``None``
    for average rows), ``kind`` (``cell``/``env-average``/``overall``) and
    ``cells``: strategy -> (mean, sd).
    """
    recs = [r for r in records if r.budget == budget]
    present = {r.strategy for r in recs}
    strategies = [s for s in PAPER_ORDER if s in present] + sorted(present - set(PAPER_ORDER))
    by_cell: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in recs:
        by_cell[(r.env, r.dataset)][r.strategy].append(float(r.score))
    envs = sorted({e for e, _ in by_cell})
    rows: list[dict[str, Any]] = []
    all_cells: list[dict[str, tuple[float, float]]] = []
    for env in envs:
        env_cells = []
        for ds in sorted((d for e, d in by_cell if e == env), key=_dataset_key):
            cells = {s: mean_sd(v) for s, v in by_cell[(env, ds)].items()}
            rows.append({"env": env, "dataset": ds, "kind": "cell", "cells": cells})
            env_cells.append(cells)
        rows.append(
            {
                "env": env,
                "dataset": None,
                "kind": "env-average",
                "cells": _average(env_cells, strategies),
            }
        )
        all_cells.extend(env_cells)
    rows.append(
        {"env": None, "dataset": None, "kind": "overall", "cells": _average(all_cells, strategies)}
    )
    return strategies, rows


def _average(
    cells: list[dict[str, tuple[float, float]]], strategies: Sequence[str]
) -> dict[str, tuple[float, float]]:
    out = {}
    for s in strategies:
        pairs = [c[s] for c in cells if s in c]
        if pairs:
            out[s] = (
                float(np.mean([m for m, _ in pairs])),
                float(np.mean([sd for _, sd in pairs])),
            )
    return out


def _bold_set(cells: dict[str, tuple[float, float]]) -> set[str]:
    # Round first: the bold entry must be the best *printed* number.
    eligible = {
        s: round(m, 1)
        for s, (m, _) in cells.items()
        if not (s in STRATEGIES and STRATEGIES[s].needs_oracle)
    }
    if not eligible:
        return set()
    top = max(eligible.values())
    return {s for s, m in eligible.items() if m == top}


def format_table(records: Sequence[ReplayRecord], budget: int, fmt: str = "markdown") -> str:
    """Render one budget's table as ``markdown`` or ``latex``."""
    strategies, rows = table_rows(records, budget)
    if fmt == "markdown":
        return _markdown(strategies, rows, budget)
    if fmt == "latex":
        return _latex(strategies, rows, budget)
    raise ValueError(f"unknown table format {fmt!r}; use markdown or latex")


def _cell(m: float, sd: float) -> str:
    return f"{m:.1f} ± {sd:.1f}"


def _markdown(strategies: list[str], rows: list[dict[str, Any]], budget: int) -> str:
    head = ["Environment", "Dataset"] + [escape.markdown(LABELS.get(s, s)) for s in strategies]
    lines = [
        f"Normalised scores (mean ± s.d. over seeds), budget {budget:,} transitions",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        bold = _bold_set(r["cells"])
        env = escape.markdown(r["env"] or "")
        ds = escape.markdown(r["dataset"]) if r["dataset"] else ""
        ds = ds or ("*Average*" if r["kind"] == "env-average" else "*Overall Average*")
        cells = []
        for s in strategies:
            if s not in r["cells"]:
                cells.append("–")
                continue
            txt = _cell(*r["cells"][s])
            if r["kind"] != "cell":
                txt = f"*{txt}*"
            cells.append(f"**{txt}**" if s in bold else txt)
        lines.append("| " + " | ".join([env, ds, *cells]) + " |")
    return "\n".join(lines)


def _latex(strategies: list[str], rows: list[dict[str, Any]], budget: int) -> str:
    offline = [s for s in strategies if s in ("ope", "best")]
    online = [s for s in strategies if s not in offline]
    cols = "cc|" + "c" * len(offline) + ("|" if offline and online else "") + "c" * len(online)
    out = [
        r"\begin{table}[htbp]",
        r"\begin{center}",
        rf"\caption{{Results for O2O-RL baselines and our approach under a "
        rf"{budget:,} online interaction budget.}}",
        rf"\begin{{tabular}}{{{cols}}}",
    ]
    grp = [r"\multicolumn{2}{c|}{Environment}"]
    if offline:
        grp.append(rf"\multicolumn{{{len(offline)}}}{{c|}}{{Offline}}")
    if online:
        grp.append(rf"\multicolumn{{{len(online)}}}{{c}}{{Online}}")
    out.append(" & ".join(grp) + r" \\")
    out.append(
        " & & "
        + " & ".join(rf"\texttt{{{_tex(LABELS.get(s, s))}}}" for s in offline + online)
        + r" \\ \hline\hline"
    )
    order = offline + online
    for r in rows:
        bold = _bold_set(r["cells"])
        cells = []
        for s in order:
            if s not in r["cells"]:
                cells.append("--")
                continue
            m, sd = r["cells"][s]
            txt = f"{m:.1f} $\\pm$ {sd:.1f}"
            if r["kind"] != "cell":
                txt = rf"\textit{{{txt}}}"
            cells.append(rf"\textbf{{{txt}}}" if s in bold else txt)
        if r["kind"] == "cell":
            label = [rf"\textsc{{{_tex(r['env'])}}}", rf"\textsc{{{_tex(r['dataset'])}}}"]
            end = r" \\"
        elif r["kind"] == "env-average":
            label = ["", r"\textit{Average}"]
            end = r" \\\hline\hline"
        else:
            label = ["", r"\textit{Overall Average}"]
            end = r" \\"
        out.append(" & ".join(label + cells) + end)
    out += [r"\end{tabular}", r"\end{center}", r"\end{table}"]
    return "\n".join(out)


def _tex(s: str) -> str:
    return escape.latex(s)

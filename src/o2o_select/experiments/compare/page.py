"""The page: ``report.md``, ``compare.json`` and ``records.json`` (:func:`compare_report`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from o2o_select.core import escape
from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.core.jsonutil import dumps_strict
from o2o_select.experiments.compare.figures import _plots
from o2o_select.experiments.compare.numbers import TAUS, _Numbers, _numbers
from o2o_select.experiments.compare.records import (
    ORACLE_MARK,
    check_records,
    is_oracle,
    md_label,
    strategy_order,
)
from o2o_select.experiments.records import ReplayRecord, records_to_json
from o2o_select.experiments.tables import format_table

FORMAT = "o2o-compare/1"


def _fmt(c: dict[str, float], digits: int = 1) -> str:
    return f"{c['point']:.{digits}f} [{c['lo']:.{digits}f}, {c['hi']:.{digits}f}]"


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def _select(
    records: Sequence[ReplayRecord],
    baselines: Sequence[str],
    budgets: Sequence[int] | None,
    seed: int,
    reps: int,
    alpha: float,
) -> tuple[list[ReplayRecord], list[int], list[str]]:
    """``(records, budgets, strategies)`` to report, after checking the records and settings."""
    recs = check_records(list(records))
    if not is_int(seed, 0):
        raise O2OError(f"the bootstrap seed must be a non-negative integer, got {seed!r}")
    if reps < 1 or not 0 < alpha < 1:
        raise O2OError(f"need reps >= 1 and 0 < alpha < 1, got reps={reps}, alpha={alpha}")
    present = sorted({int(r.budget) for r in recs})
    budget_list = list(dict.fromkeys(int(b) for b in budgets)) if budgets else present
    for b in budget_list:
        if b not in present:
            raise O2OError(
                f"no records at budget {b}; the records have {', '.join(map(str, present))}"
            )
    recs = [r for r in recs if int(r.budget) in budget_list]
    strategies = strategy_order(recs)
    for y in baselines:
        if y not in strategies:
            raise O2OError(f"baseline {y!r} is not among the strategies ({', '.join(strategies)})")
    return recs, budget_list, strategies


def _intro_lines(
    command: str | None,
    shape: str,
    strategies: Sequence[str],
    budgets: Sequence[int],
    level: str,
    reps: int,
    seed: int,
    n_seeds: int,
) -> list[str]:
    """The page's title, command line, what was compared and how the intervals were drawn."""
    lines = ["# Strategy comparison", ""]
    if command:
        lines += [f"Made by {escape.markdown_code(command)}.", ""]
    lines += [
        f"{shape}; strategies {', '.join(md_label(s) for s in strategies)}; "
        f"budgets {', '.join(f'{b:,}' for b in budgets)}.",
        f"Intervals: {level} percentile CIs of a stratified bootstrap ({reps} replications, "
        f"seed {seed}) that resamples replay seeds within each bank (rliable's protocol).",
        f"{ORACLE_MARK} uses the oracle (the bank's true values): a reference, not a competitor.",
        "",
    ]
    if n_seeds < 2:
        lines += ["**Only one seed per bank: every interval is degenerate (lo = hi).**", ""]
    return lines


def _budget_lines(
    recs: Sequence[ReplayRecord],
    b: int,
    strategies: Sequence[str],
    baselines: Sequence[str],
    aggregates: dict[str, dict[str, Any]],
    poi: dict[str, dict[str, dict[str, float]]],
    shape: str,
    level: str,
) -> list[str]:
    """Budget ``b``'s section: the paper's table, the aggregates and the improvement table."""
    lines = [
        f"## Budget {b:,}",
        "",
        format_table(recs, b),
        "",
        f"Aggregates of normalised scores over {shape} ({level} CIs)",
        "",
        "| Strategy | runs | Mean | IQM | Median |",
        "|---|---|---|---|---|",
    ]
    for s in strategies:
        a = aggregates[s]
        lines.append(
            f"| {md_label(s)} | {a['n_banks'] * a['n_seeds']} | {_fmt(a['mean'])} | "
            f"{_fmt(a['iqm'])} | {_fmt(a['median'])} |"
        )
    lines += ["", f"Probability of improvement P(X > Y) ({level} CIs; 0.5: no difference)", ""]
    if not baselines:
        return lines + ["No baselines to compare with.", ""]
    lines += [
        "| X | " + " | ".join(f"P(X > {md_label(y)})" for y in baselines) + " |",
        "|---|" + "---|" * len(baselines),
    ]
    for s in strategies:
        cells = [_fmt(poi[s][y], 2) if y in poi[s] else "–" for y in baselines]
        lines.append(f"| {md_label(s)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _sweep_lines(
    curve: dict[str, Any], curve_strats: Sequence[str], level: str, swept: bool, drawn: bool
) -> list[str]:
    """The score-versus-budget section: the figure (where ``drawn``) and its table.

    ``swept``: a sweep was run.
    """
    by_budget = curve["x"] == "budget"
    where = (
        "at every budget the banks afford, from 2 iterations (fine-tune + evaluation) "
        "up to the largest"
        if swept
        else "at the budgets of the records"
    )
    lines = [
        "## Score versus budget",
        "",
        f"Mean normalised score with its {level} CI band {where}; each score is "
        "normalised by the oracle at its budget.",
        "",
    ]
    if drawn:
        lines += ["![score versus budget](score_vs_budget.png)", ""]
    elif curve["points"]:
        lines += [
            "No figure: the curve has a single point (one budget). `o2o compare` given the "
            "banks sweeps the budgets they afford, from 2 iterations up to J.",
            "",
        ]
    if curve["points"]:
        lines += [
            ("| Budget | " if by_budget else "| k | ")
            + " | ".join(md_label(s) for s in curve_strats)
            + " |",
            "|---|" + "---|" * len(curve_strats),
        ]
        for p in curve["points"]:
            x = f"{p['budgets'][0]:,}" if by_budget else str(p["iterations"])
            lines.append(
                f"| {x} | " + " | ".join(_fmt(p["strategies"][s]) for s in curve_strats) + " |"
            )
    else:
        lines.append("No budget of the sweep is usable on every bank.")
    return lines


def _profile_lines(level: str) -> list[str]:
    """The performance-profile section (the figure)."""
    return [
        "",
        "## Performance profiles",
        "",
        "Fraction of runs (banks x seeds) with normalised score above tau, "
        f"tau = 0 .. 100, with pointwise {level} CI bands.",
        "",
        "![performance profiles](performance_profile.png)",
        "",
    ]


def compare_report(
    records: Sequence[ReplayRecord],
    out_dir: str | os.PathLike[str],
    baselines: Sequence[str] = ("oe", "ft", "ours"),
    budgets: Sequence[int] | None = None,
    seed: int = 0,
    *,
    sweep: Sequence[ReplayRecord] | None = None,
    reps: int = 2000,
    alpha: float = 0.05,
    command: str | None = None,
    sensitivity: dict[str, Any] | None = None,
) -> Path:
    """Write the comparison page ``report.md`` (with figures and ``compare.json``) to ``out_dir``.

    Parameters
    ----------
    records
        Replay records (:func:`~o2o_select.experiments.replay.replay_runs`,
        or JSON read with :func:`~o2o_select.experiments.records.records_from_json`).
    out_dir
        Output folder (created).
    baselines
        Strategies the probability of improvement compares against; each must
        be among the records.
    budgets
        Budgets to report (default: every budget in ``records``).
    seed
        Seed of the bootstrap (every section draws its own stream from it).
    sweep
        Records at the budgets of the score-versus-budget figure (from
        :func:`replay_with_sweep`); default: ``records`` themselves, all budgets.
    reps
        Bootstrap replications.
    alpha
        One minus the CI coverage (0.05: 95 %).
    command
        The command line that produced the records, printed on the page.
    sensitivity
        An OPE-sensitivity summary
        (:func:`~o2o_select.experiments.sensitivity.sensitivity_summary`): adds the
        section, ``score_vs_rho.png`` and ``compare.json``'s ``ope_sensitivity``.

    Returns
    -------
    Path
        ``out_dir / "report.md"``.

    Raises
    ------
    O2OError
        On malformed records, a budget or baseline absent from them, a ragged
        banks x seeds grid, a negative seed or bad ``reps``/``alpha``.
    """
    recs, budgets, strategies = _select(records, baselines, budgets, seed, reps, alpha)
    sweep_recs = check_records(list(sweep), "sweep records") if sweep else recs
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    level = f"{100 * (1 - alpha):g}%"
    nums = _numbers(recs, sweep_recs, budgets, baselines, seed, reps, alpha)
    banks = sorted({r.bank for r in recs})
    seeds = sorted({int(r.seed) for r in recs})
    shape = (
        f"{len(banks)} bank{'s' * (len(banks) != 1)} x {len(seeds)} seed{'s' * (len(seeds) != 1)}"
    )
    curve_strats = [
        s for s in strategies if all(s in p["strategies"] for p in nums.curve["points"])
    ]
    drawn = _plots(out, nums, curve_strats, strategies, shape)

    lines = _intro_lines(command, shape, strategies, budgets, level, reps, seed, len(seeds))
    for b in budgets:
        aggregates, poi = nums.aggregates[b], nums.poi[b]
        lines += _budget_lines(recs, b, strategies, baselines, aggregates, poi, shape, level)
    lines += _sweep_lines(nums.curve, curve_strats, level, bool(sweep), drawn)
    lines += _profile_lines(level)
    doc = _numbers_doc(command, banks, seeds, strategies, baselines, budgets, reps, alpha, seed,
                       nums)  # fmt: skip
    if sensitivity is not None:
        from o2o_select.experiments.sensitivity import plot_sensitivity, sensitivity_lines

        lines += sensitivity_lines(sensitivity, budgets, strategies)
        plot_sensitivity(sensitivity, budgets, strategies, out / "score_vs_rho.png")
        doc["ope_sensitivity"] = sensitivity
    return _write_files(out, doc, recs, lines)


def _numbers_doc(
    command: str | None,
    banks: list[str],
    seeds: list[int],
    strategies: list[str],
    baselines: Sequence[str],
    budgets: list[int],
    reps: int,
    alpha: float,
    seed: int,
    nums: _Numbers,
) -> dict[str, Any]:
    """The content of ``compare.json``: every number on the page, with what it was made from."""
    return {
        "format": FORMAT,
        "command": command,
        "banks": banks,
        "seeds": seeds,
        "strategies": strategies,
        "oracle_strategies": [s for s in strategies if is_oracle(s)],
        "baselines": list(baselines),
        "budgets": budgets,
        "bootstrap": {"reps": reps, "alpha": alpha, "seed": seed, "stratified_by": "bank"},
        "aggregates": {str(b): nums.aggregates[b] for b in budgets},
        "probability_of_improvement": {str(b): nums.poi[b] for b in budgets},
        "score_vs_budget": nums.curve,
        "performance_profile": {
            "taus": TAUS.tolist(),
            **{str(b): nums.profiles[b] for b in budgets},
        },
    }


def _write_files(
    out: Path, numbers: dict[str, Any], recs: Sequence[ReplayRecord], lines: list[str]
) -> Path:
    """Write ``compare.json``, ``records.json`` (records without histories) and ``report.md``."""
    _write(out / "compare.json", dumps_strict(numbers, indent=1))  # NaN -> null: strict JSON
    slim = records_to_json([dataclasses.replace(r, history=None) for r in recs])
    _write(out / "records.json", dumps_strict(slim, indent=1))
    report = out / "report.md"
    _write(report, "\n".join(lines))
    return report

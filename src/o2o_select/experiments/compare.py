"""A report page comparing selection strategies on curve banks (rliable style).

:func:`compare_report` turns replay records (:func:`o2o_select.experiments.replay.replay`)
into ``report.md`` with

1. the paper's table per budget (:func:`o2o_select.experiments.tables.format_table`);
2. per budget, mean, IQM and median normalised score of every strategy with
   95 % stratified-bootstrap CIs over banks (tasks) x replay seeds (runs);
3. the probability of improvement of each strategy over each baseline, with CIs;
4. a score-versus-budget figure (mean and CI band per strategy);
5. performance profiles (fraction of runs with normalised score above tau);

plus ``compare.json`` with every number on the page and ``records.json`` with
the records it was computed from (``o2o compare --from-json`` reads it back).
The statistics live in :mod:`o2o_select.experiments.stats`.

Strategies that use the oracle (``best``: the true values of the bank) are
included as references and marked with a dagger; they are never competitors.

Caveat on the CIs: replay seeds pair strategies (common random numbers), but
the bootstrap, like rliable's, resamples each strategy's runs independently.
The normalised score is relative to the oracle *at that budget*, so a curve in
the score-versus-budget figure can fall while the raw value rises.
"""

from __future__ import annotations

import json
import math
import os
import zlib
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank import CurveBank
from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_savefig, atomic_write_text
from o2o_select.core.strategies import PAPER_ORDER, STRATEGIES
from o2o_select.experiments import stats
from o2o_select.experiments.replay import ReplaySpec, check_bank_for, replay
from o2o_select.experiments.tables import LABELS, format_table

#: Keys every record must carry.
REQUIRED_KEYS = ("bank", "env", "dataset", "strategy", "seed", "budget", "score")
#: Performance-profile thresholds (normalised score).
TAUS = np.linspace(0.0, 100.0, 101)
#: Mark of strategies that use the oracle.
ORACLE_MARK = "†"
FORMAT = "o2o-compare/1"

_AGGREGATES: dict[str, Callable[..., Any]] = {
    "mean": np.mean,
    "iqm": stats.iqm,
    "median": np.median,
}


# -- records ------------------------------------------------------------------
def is_oracle(strategy: str) -> bool:
    """Whether ``strategy`` uses the oracle (true values), i.e. is a reference only."""
    return strategy in STRATEGIES and STRATEGIES[strategy].needs_oracle


def label(strategy: str) -> str:
    """Display name of ``strategy``, with :data:`ORACLE_MARK` for oracle strategies."""
    return LABELS.get(strategy, strategy) + (ORACLE_MARK if is_oracle(strategy) else "")


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def check_records(records: Any, where: str = "records") -> list[dict[str, Any]]:
    """Validate replay records (a list of dicts with :data:`REQUIRED_KEYS`).

    Parameters
    ----------
    records
        Candidate records, e.g. parsed from ``o2o replay --json``.
    where
        Name used in error messages (a file name).

    Returns
    -------
    list of dict
        ``records``, unchanged.

    Raises
    ------
    O2OError
        If ``records`` is not a non-empty list of records, a key is missing,
        ``budget``/``seed`` is not an integer or ``score`` not a finite number.
    """
    if not isinstance(records, list) or not records:
        raise O2OError(f"{where}: expected a non-empty JSON list of replay records")
    for k, r in enumerate(records):
        if not isinstance(r, dict):
            raise O2OError(f"{where}: record {k} is not an object")
        missing = [key for key in REQUIRED_KEYS if key not in r]
        if missing:
            raise O2OError(f"{where}: record {k} lacks {', '.join(missing)}")
        if not _is_int(r["budget"]) or not _is_int(r["seed"]):
            raise O2OError(f"{where}: record {k}: budget and seed must be integers")
        s = r["score"]
        if isinstance(s, bool) or not isinstance(s, int | float) or not math.isfinite(s):
            raise O2OError(f"{where}: record {k}: score must be a finite number, got {s!r}")
    return records


def strategy_order(records: Sequence[dict[str, Any]]) -> list[str]:
    """Strategies present in ``records``: the paper's order, then the rest alphabetically.

    The order of :func:`o2o_select.experiments.tables.table_rows`.
    """
    present = {r["strategy"] for r in records}
    return [s for s in PAPER_ORDER if s in present] + sorted(present - set(PAPER_ORDER))


def score_grid(
    records: Sequence[dict[str, Any]], key: str, value: Any
) -> tuple[list[str], list[int], dict[str, np.ndarray]]:
    """Scores of the records with ``record[key] == value`` as ``(n_banks, n_seeds)`` arrays.

    Parameters
    ----------
    records
        Replay records.
    key, value
        Selection, e.g. ``("budget", 16000)``.

    Returns
    -------
    tuple
        ``(banks, seeds, {strategy: scores})``, banks and seeds sorted; row
        ``t`` of every array is bank ``banks[t]``, column ``r`` seed ``seeds[r]``.

    Raises
    ------
    O2OError
        If some strategy lacks, or repeats, a (bank, seed) pair: the bootstrap
        needs the same banks x seeds grid for every strategy.
    """
    sel = [r for r in records if r[key] == value]
    if not sel:
        raise O2OError(f"no records with {key} {value}")
    banks = sorted({r["bank"] for r in sel})
    seeds = sorted({int(r["seed"]) for r in sel})
    cells: dict[str, dict[tuple[str, int], float]] = defaultdict(dict)
    for r in sel:
        cell = (r["bank"], int(r["seed"]))
        if cell in cells[r["strategy"]]:
            raise O2OError(
                f"{key} {value}: two records for {r['strategy']} on {cell[0]}, seed {cell[1]}"
            )
        cells[r["strategy"]][cell] = float(r["score"])
    out = {}
    for s in strategy_order(sel):
        missing = [(b, sd) for b in banks for sd in seeds if (b, sd) not in cells[s]]
        if missing:
            b, sd = missing[0]
            raise O2OError(
                f"{key} {value}: {s} has no record for {b}, seed {sd} "
                f"({len(missing)} missing); every strategy needs every bank x seed"
            )
        out[s] = np.array([[cells[s][(b, sd)] for sd in seeds] for b in banks])
    return banks, seeds, out


# -- the budget sweep -----------------------------------------------------------
def max_budget(bank: CurveBank) -> int:
    """Largest budget the bank affords: ``floor(N / finetune_steps) + 1 <= n_checkpoints``."""
    return bank.n_checkpoints * bank.finetune_steps - 1


def sweep_iterations(
    bank: CurveBank, strategies: Sequence[str], variants: dict[str, tuple[str, Any]] | None = None
) -> list[int]:
    """Iteration counts ``k`` of the score-versus-budget sweep on ``bank``.

    Budgets are ``k * (finetune_steps + eval_steps)`` for ``k = 2 ..
    floor(max_budget / (finetune_steps + eval_steps))`` (:func:`max_budget`),
    keeping those every strategy can use (:func:`check_bank_for`) and whose
    normaliser is defined (oracle above the random value).

    Parameters
    ----------
    bank
        The curve bank.
    strategies
        Strategies to be replayed.
    variants
        Named variants among ``strategies`` (:attr:`ReplaySpec.variants`).

    Returns
    -------
    list of int
        The ``k`` values, ascending (possibly empty).
    """
    step = bank.finetune_steps + bank.eval_steps
    out = []
    for k in range(2, max_budget(bank) // step + 1):
        try:
            check_bank_for(bank, k * step, strategies, variants)
        except O2OError:
            continue
        if bank.oracle_value(k * step) > bank.random_value:
            out.append(k)
    return out


def replay_with_sweep(
    banks: Sequence[CurveBank],
    spec: ReplaySpec,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    include_main: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Replay ``spec`` on ``banks`` and at the sweep budgets, in one pass per bank.

    The sweep uses the iteration counts ``k`` every bank allows
    (:func:`sweep_iterations`); a bank is replayed at its own ``k * (finetune +
    eval)``.  Budgets shared by ``spec`` and the sweep are replayed once.

    Parameters
    ----------
    banks
        Loaded banks (their ``path`` is replayed).
    spec
        Budgets, seeds, strategies and Algorithm 1's settings of the main tables.
    workers, progress
        As for :func:`~o2o_select.experiments.replay.replay`.
    include_main
        Whether to replay ``spec.budgets`` too; ``False`` replays the sweep
        only (the records come from elsewhere) and returns no records.

    Returns
    -------
    tuple
        ``(records, sweep)``: the records at ``spec.budgets``, and the sweep's
        records, each with an extra ``iterations`` key (``k``).
    """
    ks = sorted(
        set.intersection(*(set(sweep_iterations(b, spec.strategies, spec.variants)) for b in banks))
    )
    groups: dict[int, list[str]] = defaultdict(list)
    for b in banks:
        if not b.path:
            raise O2OError(f"{b.where}: the sweep replays banks from files; this one has no path")
        groups[b.finetune_steps + b.eval_steps].append(str(b.path))
    records: list[dict[str, Any]] = []
    sweep: list[dict[str, Any]] = []
    for step, paths in groups.items():
        k_of = {k * step: k for k in ks}
        budgets = tuple(sorted((set(spec.budgets) if include_main else set()) | set(k_of)))
        if not budgets:
            continue
        sub = ReplaySpec(
            budgets=budgets,
            seeds=spec.seeds,
            strategies=spec.strategies,
            ours=spec.ours,
            ope_field=spec.ope_field,
            variants=spec.variants,
        )
        for r in replay(paths, sub, workers=workers, progress=progress):
            if include_main and r["budget"] in spec.budgets:
                records.append(r)
            if r["budget"] in k_of:
                sweep.append({**r, "iterations": k_of[r["budget"]]})
    return records, sweep


# -- numbers --------------------------------------------------------------------
def _rng(seed: int, *key: Any) -> np.random.Generator:
    """Independent stream per (section, budget, strategy, ...): order-free and reproducible."""
    return np.random.default_rng([seed, zlib.crc32("|".join(map(str, key)).encode())])


def _ci(t: tuple[float, float, float]) -> dict[str, float]:
    return {"point": t[0], "lo": t[1], "hi": t[2]}


def _aggregates(
    grid: dict[str, np.ndarray], budget: Any, seed: int, reps: int, alpha: float
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for s, a in grid.items():
        row: dict[str, Any] = {
            "n_banks": int(a.shape[0]),
            "n_seeds": int(a.shape[1]),
            "oracle": is_oracle(s),
        }
        for name, fn in _AGGREGATES.items():
            row[name] = _ci(
                stats.stratified_bootstrap_ci(
                    a, fn, reps=reps, alpha=alpha, rng=_rng(seed, "agg", budget, s, name)
                )
            )
        out[s] = row
    return out


def _improvement(
    grid: dict[str, np.ndarray],
    baselines: Sequence[str],
    budget: int,
    seed: int,
    reps: int,
    alpha: float,
) -> dict[str, dict[str, dict[str, float]]]:
    out: dict[str, dict[str, dict[str, float]]] = {}
    for s, a in grid.items():
        out[s] = {}
        for b in baselines:
            if b != s:
                out[s][b] = _ci(
                    stats.probability_of_improvement_ci(
                        a, grid[b], reps=reps, alpha=alpha, rng=_rng(seed, "poi", budget, s, b)
                    )
                )
    return out


def _profiles(
    grid: dict[str, np.ndarray], budget: int, seed: int, reps: int, alpha: float
) -> dict[str, dict[str, list[float]]]:
    out = {}
    for s, a in grid.items():
        p, lo, hi = stats.performance_profile_ci(
            a, TAUS, reps=reps, alpha=alpha, rng=_rng(seed, "profile", budget, s)
        )
        out[s] = {"point": p.tolist(), "lo": lo.tolist(), "hi": hi.tolist()}
    return out


def _sweep_numbers(
    sweep: Sequence[dict[str, Any]], seed: int, reps: int, alpha: float
) -> dict[str, Any]:
    """Mean score with CI at each sweep point; x is the budget when all banks share it."""
    use_k = bool(sweep) and all("iterations" in r for r in sweep)
    key = "iterations" if use_k else "budget"
    points: list[dict[str, Any]] = []
    for x in sorted({r[key] for r in sweep}):
        _, _, grid = score_grid(sweep, key, x)
        budgets = sorted({int(r["budget"]) for r in sweep if r[key] == x})
        points.append(
            {
                "iterations": int(x) if use_k else None,
                "budgets": budgets,
                "strategies": {
                    s: _ci(
                        stats.stratified_bootstrap_ci(
                            a, np.mean, reps=reps, alpha=alpha, rng=_rng(seed, "sweep", x, s)
                        )
                    )
                    for s, a in grid.items()
                },
            }
        )
    by_budget = all(len(p["budgets"]) == 1 for p in points)
    return {"x": "budget" if by_budget else "iterations", "points": points}


# -- figures --------------------------------------------------------------------
def _style(k: int, strategy: str) -> dict[str, Any]:
    if is_oracle(strategy):
        return {"color": "0.45", "linestyle": "--"}
    return {"color": f"C{k % 10}", "linestyle": "-"}


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, ncols, sharey=True, squeeze=False)[0]


def plot_score_vs_budget(
    numbers: dict[str, Any], strategies: Sequence[str], path: Path, title: str
) -> Path:
    """Mean normalised score and CI band per strategy against the budget (or iterations)."""
    fig, (ax,) = _figure(8, 4.8)
    pts = numbers["points"]
    by_budget = numbers["x"] == "budget"
    x = np.array([p["budgets"][0] / 1000 if by_budget else p["iterations"] for p in pts])
    for k, s in enumerate(strategies):
        m = np.array([p["strategies"][s]["point"] for p in pts])
        lo = np.array([p["strategies"][s]["lo"] for p in pts])
        hi = np.array([p["strategies"][s]["hi"] for p in pts])
        st = _style(k, s)
        ax.plot(
            x,
            m,
            marker="o",
            markersize=3.5,
            linewidth=1.6,
            label=label(s) + (" (oracle)" if is_oracle(s) else ""),
            **st,
        )
        ax.fill_between(x, lo, hi, color=st["color"], alpha=0.18, linewidth=0)
    ax.set_xlabel(
        "online budget N (K transitions)"
        if by_budget
        else "budget in iterations k (N = k x (fine-tune + evaluation steps) per bank)"
    )
    ax.set_ylabel("normalised score (mean, 95% CI)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    atomic_savefig(fig, path, dpi=120)
    return path


def plot_profiles(
    profiles: dict[int, dict[str, dict[str, list[float]]]],
    strategies: Sequence[str],
    path: Path,
    title: str,
) -> Path:
    """Performance profiles, one panel per budget, with CI bands."""
    budgets = list(profiles)
    fig, axes = _figure(4.2 * len(budgets) + 1.8, 4.2, ncols=len(budgets))
    for ax, b in zip(axes, budgets, strict=True):
        for k, s in enumerate(strategies):
            p = profiles[b][s]
            st = _style(k, s)
            ax.plot(TAUS, p["point"], linewidth=1.6, label=label(s), **st)
            ax.fill_between(TAUS, p["lo"], p["hi"], color=st["color"], alpha=0.18, linewidth=0)
        ax.set_title(f"budget {int(b):,}")
        ax.set_xlabel(r"normalised score $\tau$")
        ax.set_xlim(0, 100)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"fraction of runs with score $> \tau$")
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    fig.suptitle(title)
    atomic_savefig(fig, path, dpi=120)
    return path


# -- the page -------------------------------------------------------------------
def _fmt(c: dict[str, float], digits: int = 1) -> str:
    return f"{c['point']:.{digits}f} [{c['lo']:.{digits}f}, {c['hi']:.{digits}f}]"


def _write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


@dataclass(frozen=True)
class _Numbers:
    """The page's bootstrap numbers: per budget aggregates, improvement, profiles; the curve."""

    aggregates: dict[int, dict[str, dict[str, Any]]]
    poi: dict[int, dict[str, dict[str, dict[str, float]]]]
    profiles: dict[int, dict[str, dict[str, list[float]]]]
    curve: dict[str, Any]


def _numbers(
    recs: Sequence[dict[str, Any]],
    sweep_recs: Sequence[dict[str, Any]],
    budgets: Sequence[int],
    baselines: Sequence[str],
    seed: int,
    reps: int,
    alpha: float,
) -> _Numbers:
    """The page's numbers, each section from its own bootstrap stream (:func:`_rng`)."""
    grids = {b: score_grid(recs, "budget", b) for b in budgets}
    aggregates = {b: _aggregates(grids[b][2], b, seed, reps, alpha) for b in budgets}
    poi = {b: _improvement(grids[b][2], baselines, b, seed, reps, alpha) for b in budgets}
    profiles = {b: _profiles(grids[b][2], b, seed, reps, alpha) for b in budgets}
    curve = _sweep_numbers(sweep_recs, seed, reps, alpha)
    return _Numbers(aggregates, poi, profiles, curve)


def _plots(
    out: Path, nums: _Numbers, curve_strats: Sequence[str], strategies: Sequence[str], shape: str
) -> None:
    """Draw ``score_vs_budget.png`` and ``performance_profile.png`` into ``out``."""
    plot_score_vs_budget(
        nums.curve, curve_strats, out / "score_vs_budget.png", f"Score versus budget ({shape})"
    )
    plot_profiles(
        nums.profiles,
        strategies,
        out / "performance_profile.png",
        f"Performance profiles ({shape})",
    )


def _select(
    records: Sequence[dict[str, Any]],
    baselines: Sequence[str],
    budgets: Sequence[int] | None,
    seed: int,
    reps: int,
    alpha: float,
) -> tuple[list[dict[str, Any]], list[int], list[str]]:
    """``(records, budgets, strategies)`` to report, after checking the records and settings."""
    recs = check_records(list(records))
    if not is_int(seed, 0):
        raise O2OError(f"the bootstrap seed must be a non-negative integer, got {seed!r}")
    if reps < 1 or not 0 < alpha < 1:
        raise O2OError(f"need reps >= 1 and 0 < alpha < 1, got reps={reps}, alpha={alpha}")
    present = sorted({int(r["budget"]) for r in recs})
    budget_list = list(dict.fromkeys(int(b) for b in budgets)) if budgets else present
    for b in budget_list:
        if b not in present:
            raise O2OError(
                f"no records at budget {b}; the records have {', '.join(map(str, present))}"
            )
    recs = [r for r in recs if int(r["budget"]) in budget_list]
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
        lines += [f"Made by `{command}`.", ""]
    lines += [
        f"{shape}; strategies {', '.join(label(s) for s in strategies)}; "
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
    recs: Sequence[dict[str, Any]],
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
            f"| {label(s)} | {a['n_banks'] * a['n_seeds']} | {_fmt(a['mean'])} | "
            f"{_fmt(a['iqm'])} | {_fmt(a['median'])} |"
        )
    lines += ["", f"Probability of improvement P(X > Y) ({level} CIs; 0.5: no difference)", ""]
    if not baselines:
        return lines + ["No baselines to compare with.", ""]
    lines += [
        "| X | " + " | ".join(f"P(X > {label(y)})" for y in baselines) + " |",
        "|---|" + "---|" * len(baselines),
    ]
    for s in strategies:
        cells = [_fmt(poi[s][y], 2) if y in poi[s] else "–" for y in baselines]
        lines.append(f"| {label(s)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _sweep_lines(
    curve: dict[str, Any], curve_strats: Sequence[str], level: str, swept: bool
) -> list[str]:
    """The score-versus-budget section: the figure and its table (``swept``: a sweep was run)."""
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
        "![score versus budget](score_vs_budget.png)",
        "",
    ]
    if curve["points"]:
        lines += [
            ("| Budget | " if by_budget else "| k | ")
            + " | ".join(label(s) for s in curve_strats)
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
    records: Sequence[dict[str, Any]],
    out_dir: str | os.PathLike[str],
    baselines: Sequence[str] = ("oe", "ft", "ours"),
    budgets: Sequence[int] | None = None,
    seed: int = 0,
    *,
    sweep: Sequence[dict[str, Any]] | None = None,
    reps: int = 2000,
    alpha: float = 0.05,
    command: str | None = None,
) -> Path:
    """Write the comparison page ``report.md`` (with figures and ``compare.json``) to ``out_dir``.

    Parameters
    ----------
    records
        Replay records (:func:`~o2o_select.experiments.replay.replay`).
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
    banks = sorted({r["bank"] for r in recs})
    seeds = sorted({int(r["seed"]) for r in recs})
    shape = (
        f"{len(banks)} bank{'s' * (len(banks) != 1)} x {len(seeds)} seed{'s' * (len(seeds) != 1)}"
    )
    curve_strats = [
        s for s in strategies if all(s in p["strategies"] for p in nums.curve["points"])
    ]
    _plots(out, nums, curve_strats, strategies, shape)

    lines = _intro_lines(command, shape, strategies, budgets, level, reps, seed, len(seeds))
    for b in budgets:
        aggregates, poi = nums.aggregates[b], nums.poi[b]
        lines += _budget_lines(recs, b, strategies, baselines, aggregates, poi, shape, level)
    lines += _sweep_lines(nums.curve, curve_strats, level, bool(sweep))
    lines += _profile_lines(level)
    doc = _numbers_doc(command, banks, seeds, strategies, baselines, budgets, reps, alpha, seed,
                       nums)  # fmt: skip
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
    out: Path, numbers: dict[str, Any], recs: Sequence[dict[str, Any]], lines: list[str]
) -> Path:
    """Write ``compare.json``, ``records.json`` (records without histories) and ``report.md``."""
    _write(out / "compare.json", json.dumps(numbers, indent=1))
    slim = [{k: v for k, v in r.items() if k != "history"} for r in recs]
    _write(out / "records.json", json.dumps(slim, indent=1))
    report = out / "report.md"
    _write(report, "\n".join(lines))
    return report

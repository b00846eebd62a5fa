"""``o2o replay``: strategies on recorded curve banks, printed as the paper's tables."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from o2o_select.cli import app
from o2o_select.cli.options import (
    FORECAST,
    MaxRootOpt,
    ModelOpt,
    OpeFieldOpt,
    PseudoOpt,
    QuantileOpt,
    SimulationsOpt,
    StandardizeOpt,
    UnfittableOpt,
    WorkersOpt,
    forecast_settings,
)
from o2o_select.core import escape
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies import PAPER_ORDER

if TYPE_CHECKING:
    from o2o_select.experiments.records import ReplayRecord

#: Options that take several space-separated values (``--budget 160000 320000``, or
#: ``-b 160000 320000``; ``--baselines`` is ``o2o compare``'s).
#: click options have a fixed arity, so these are expanded to repeated options
#: before click parses them (see :func:`expand_multi_options`).
#: The spellings of the budget option (its values are integers).
BUDGET_OPTIONS = ("--budget", "-b")
MULTI_VALUE_OPTIONS = (*BUDGET_OPTIONS, "--strategies", "--baselines")


def expand_multi_options(
    argv: list[str], options: tuple[str, ...] = MULTI_VALUE_OPTIONS
) -> list[str]:
    """Rewrite ``--opt a b c`` as ``--opt a --opt b --opt c``.

    Values are taken greedily while they look like values of that option:
    integers for ``--budget``, known strategy names (or comma lists) for
    ``--strategies`` and ``--baselines``; anything else (a bank path, another option) ends the run.
    """
    from o2o_select.core.strategies import STRATEGIES

    def is_value(opt: str, tok: str) -> bool:
        """Whether ``tok`` reads as a value of ``opt`` (an integer or a list of strategy names)."""
        if tok.startswith("-"):
            return False
        if opt in BUDGET_OPTIONS:
            return tok.replace("_", "").isdigit()
        return all(t in STRATEGIES for t in tok.split(",") if t)

    out: list[str] = []
    k = 0
    while k < len(argv):
        tok = argv[k]
        out.append(tok)
        k += 1
        if tok in options:
            first = True
            while k < len(argv) and (first or is_value(tok, argv[k])):
                if not first:
                    out.append(tok)
                out.append(argv[k])
                k += 1
                first = False
    return out


def _split_strategies(values: list[str]) -> list[str]:
    out: list[str] = []
    for v in values:
        out.extend(t.strip().lower() for t in v.split(",") if t.strip())
    return out


def _replay_progress(n: int) -> Callable[[str], None] | None:
    """A callback printing ``[k/n] replayed PATH`` on stderr per bank replayed (none for one)."""
    done = [0]

    def progress(path: str) -> None:
        """Count one more replayed bank and print ``[k/n] replayed PATH`` on stderr."""
        done[0] += 1
        print(f"[{done[0]}/{n}] replayed {escape.terminal(path)}", file=sys.stderr)

    return progress if n > 1 else None


def _check_writable(path: Path, opt: str) -> None:
    """Refuse, before any work, an output file that cannot be written."""
    import tempfile

    if path.is_dir():
        raise O2OError(f"{opt} {path}: is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as e:
        raise O2OError(f"{opt} {path}: cannot write there ({e.strerror or e})") from None


_BanksArg = Annotated[list[Path], typer.Argument(help="Curve bank files (.json or .json.gz).")]
_BudgetOpt = Annotated[
    list[int],
    typer.Option("--budget", "-b", help="Online budget(s) N; several print several tables."),
]
_SeedsOpt = Annotated[int, typer.Option("--seeds", "-s", help="Number of replay seeds (0..S-1).")]
_StrategiesOpt = Annotated[
    list[str] | None,
    typer.Option("--strategies", help="Strategies (default: ope best oe ft ours)."),
]
_JsonOpt = Annotated[
    Path | None,
    typer.Option("--json", help="Write one flat record per (bank, strategy, seed)."),
]
_FormatOpt = Annotated[str, typer.Option("--format", help="Table format: markdown or latex.")]
_PlotOpt = Annotated[
    Path | None,
    typer.Option("--plot", help="Draw the ours timeline (first seed) per bank into DIR."),
]
_TraceOpt = Annotated[
    bool,
    typer.Option(
        "--trace",
        help="After the tables, print each bank's ranked pool and every run's steps "
        "with the true value of each checkpoint.",
    ),
]


@app.command("replay")
def replay_cmd(
    banks: _BanksArg,
    budget: _BudgetOpt,
    seeds: _SeedsOpt = 4,
    strategies: _StrategiesOpt = None,
    json_out: _JsonOpt = None,
    fmt: _FormatOpt = "markdown",
    plot: _PlotOpt = None,
    model: ModelOpt = FORECAST.model,
    simulations: SimulationsOpt = FORECAST.simulations,
    quantile: QuantileOpt = FORECAST.quantile,
    pseudo: PseudoOpt = FORECAST.pseudo_observations,
    max_root: MaxRootOpt = FORECAST.max_root,
    unfittable: UnfittableOpt = FORECAST.unfittable,
    standardize: StandardizeOpt = FORECAST.standardize,
    workers: WorkersOpt = None,
    ope_field: OpeFieldOpt = "ope",
    trace: _TraceOpt = False,
) -> None:
    """Replay strategies on curve banks and print the paper's tables (one per budget)."""
    from o2o_select.experiments.replay import ReplaySpec, replay_runs
    from o2o_select.experiments.tables import format_table

    _check_options(fmt, seeds, workers, json_out)
    strats = _split_strategies(strategies) if strategies else list(PAPER_ORDER)
    spec = ReplaySpec(
        budgets=tuple(budget),
        seeds=tuple(range(seeds)),
        strategies=tuple(dict.fromkeys(strats)),
        ours=forecast_settings(
            model, simulations, quantile, pseudo, max_root, unfittable, standardize
        ),
        ope_field=ope_field,
    )
    for b in banks:
        if not b.exists():
            raise O2OError(f"{b}: no such curve bank")
    t0 = time.perf_counter()
    records = replay_runs(
        [str(b) for b in banks], spec, workers=workers, progress=_replay_progress(len(banks))
    )
    print(f"replayed {len(records)} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for n_budget in spec.budgets:
        print(format_table(records, n_budget, fmt))
        print()
    if json_out is not None:
        from o2o_select.core.fsutil import atomic_write_text
        from o2o_select.core.jsonutil import dumps_strict
        from o2o_select.experiments.records import records_to_json

        atomic_write_text(json_out, dumps_strict(records_to_json(records), indent=1))
        print(f"wrote {len(records)} records to {json_out}", file=sys.stderr)
    if plot is not None:
        _plot_timelines(banks, records, spec.budgets, spec.seeds[0], plot)
    if trace:
        _print_traces(banks, records, ope_field)


def _check_options(fmt: str, seeds: int, workers: int | None, json_out: Path | None) -> None:
    """Refuse, before any work, a bad ``--format``, ``--seeds``, ``--workers`` or ``--json``."""
    if fmt not in ("markdown", "latex"):
        raise O2OError(f"--format must be markdown or latex, got {fmt!r}")
    if seeds < 1:
        raise O2OError(f"--seeds must be >= 1, got {seeds}")
    if workers is not None and workers < 1:
        raise O2OError(f"--workers must be >= 1, got {workers}")
    if json_out is not None:
        _check_writable(json_out, "--json")


def _print_traces(banks: list[Path], records: list[ReplayRecord], ope_field: str) -> None:
    """Print each bank's pool in ranking order, then every record's steps (``--trace``)."""
    from o2o_select.core.bank import load_bank
    from o2o_select.experiments.replay import rank_by
    from o2o_select.experiments.trace import format_pool, format_trace

    for path in banks:
        bank = rank_by(load_bank(str(path)), ope_field)
        print(f"## {escape.terminal(path.name)}: the pool ranked by {escape.terminal(ope_field)}\n")
        print(format_pool(bank, ope_field))
        print()
        for r in records:
            if r.bank == path.name:
                print(format_trace(bank, r))
                print()


def _plot_timelines(
    banks: list[Path],
    records: list[ReplayRecord],
    budgets: tuple[int, ...],
    seed: int,
    plot: Path,
) -> None:
    """Draw the ours timeline of seed ``seed`` per bank and budget into folder ``plot``."""
    from o2o_select.core.bank import load_bank
    from o2o_select.experiments.timeline import plot_ours_timeline

    plot.mkdir(parents=True, exist_ok=True)
    for path in banks:
        bank = load_bank(str(path))
        for n_budget in budgets:
            recs = [
                r
                for r in records
                if r.bank == path.name
                and r.budget == n_budget
                and r.strategy == "ours"
                and r.seed == seed
            ]
            if recs:
                stem = path.name.removesuffix(".gz").removesuffix(".json")
                out = plot_ours_timeline(bank, recs[0], plot / f"{stem}-N{n_budget}-ours.png")
                print(f"wrote {out}", file=sys.stderr)

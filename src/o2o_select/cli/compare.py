"""``o2o compare``: an rliable-style report page comparing strategies on curve banks."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.options import (
    FORECAST,
    FORECAST_OPTIONS,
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
from o2o_select.cli.replay import _replay_progress, _split_strategies
from o2o_select.core.checks import check_depth
from o2o_select.core.errors import O2OError
from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.core.fsutil import read_input_bytes
from o2o_select.core.jsonutil import load_json_text
from o2o_select.core.strategies import PAPER_ORDER

if TYPE_CHECKING:
    from o2o_select.experiments.records import ReplayRecord

DEFAULT_STRATEGIES = PAPER_ORDER
DEFAULT_BASELINES = ("oe", "ft", "ours")


def _known(names: list[str], what: str) -> list[str]:
    from o2o_select.core.strategies import STRATEGIES

    for s in names:
        if s not in STRATEGIES:
            raise O2OError(f"unknown strategy {s!r} in {what}; choose from {', '.join(STRATEGIES)}")
    return list(dict.fromkeys(names))


def _load_records(path: Path) -> list[ReplayRecord]:
    from o2o_select.experiments.records import records_from_json

    where = f"--from-json {path}"
    obj = load_json_text(read_input_bytes(path, "replay records"), where)
    return records_from_json(check_depth(obj, where), str(path))


_BanksArg = Annotated[
    list[Path] | None, typer.Argument(help="Curve bank files (.json or .json.gz).")
]
_BudgetOpt = Annotated[
    list[int] | None,
    typer.Option(
        "--budget",
        "-b",
        help="Online budget(s) N of the tables "
        "(with --from-json: default, every budget of the records).",
    ),
]
_SeedsOpt = Annotated[
    int,
    typer.Option(
        "--seeds",
        "-s",
        help="Number of replay seeds (0..S-1); with --from-json the records' seeds are used.",
    ),
]
_StrategiesOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--strategies",
        help="Strategies (default: ope best oe ft ours; with --from-json: all in the records).",
    ),
]
_BaselinesOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--baselines",
        help="Baselines of the probability of improvement (default: oe,ft,ours, those replayed).",
    ),
]
_OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="Report folder (default runs/compare-<time>)."),
]
_FromJsonOpt = Annotated[
    Path | None,
    typer.Option(
        "--from-json",
        help="Records of `o2o replay --json` (or a report's records.json) "
        "instead of replaying; BANKs, if given, are replayed only for the "
        "score-versus-budget sweep.",
    ),
]
_RepsOpt = Annotated[int, typer.Option("--reps", help="Bootstrap replications.")]
_SensitivityOpt = Annotated[
    str | None,
    typer.Option(
        "--sensitivity",
        help="Add the OPE-sensitivity section: replay every strategy with the ranking replaced "
        "by v0 degraded to these comma-separated rank correlations (e.g. "
        "1,0.8,0.6,0.4,0.2,0,-0.2), and by each estimate all banks record.",
    ),
]
_SensitivityDrawsOpt = Annotated[
    int, typer.Option("--sensitivity-draws", help="Seeded draws per correlation level below 1.")
]
_BootstrapSeedOpt = Annotated[int, typer.Option("--bootstrap-seed", help="Seed of the bootstrap.")]


def _check_options(
    bank_paths: list[Path],
    budget: list[int] | None,
    seeds: int,
    reps: int,
    bootstrap_seed: int,
    workers: int | None,
    from_json: Path | None,
) -> None:
    """Refuse, before any work, an option out of range or a missing curve bank."""
    if seeds < 1:
        raise O2OError(f"--seeds must be >= 1, got {seeds}")
    if reps < 1:
        raise O2OError(f"--reps must be >= 1, got {reps}")
    if bootstrap_seed < 0:
        raise O2OError(f"--bootstrap-seed must be >= 0, got {bootstrap_seed}")
    if workers is not None and workers < 1:
        raise O2OError(f"--workers must be >= 1, got {workers}")
    if from_json is None and not bank_paths:
        raise O2OError("give at least one curve bank (or --from-json RECORDS)")
    if from_json is None and not budget:
        raise O2OError("give at least one --budget")
    for b in budget or []:
        if b <= 0:
            raise O2OError(f"--budget must be a positive integer, got {b}")
    for p in bank_paths:
        if not p.exists():
            raise O2OError(f"{p}: no such curve bank")


def _sensitivity_fields(
    text: str | None, draws: int, bank_paths: list[Path], ope_field: str
) -> list[str]:
    """The rankings of ``--sensitivity`` (none without it), checked before any work."""
    from o2o_select.experiments.sensitivity import level_fields

    if text is None:
        return []
    if not bank_paths:
        raise O2OError("--sensitivity replays the banks: give them")
    try:
        rhos = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        rhos = []
    if not rhos:
        raise O2OError(f"--sensitivity: expected comma-separated numbers in [-1, 1], got {text!r}")
    return [f for f in level_fields(rhos, draws) if f != ope_field]


def _sensitivity(
    loaded: list[Any], spec: Any, fields: list[str], workers: int | None
) -> list[ReplayRecord]:
    """Replays of ``spec`` with each ranking of ``fields`` (progress and time on stderr)."""
    import dataclasses

    from o2o_select.experiments.compare import bank_labels, replay_labelled

    paths = [str(b.path) for b in loaded]
    labels = bank_labels(paths)
    out: list[ReplayRecord] = []
    t0 = time.perf_counter()
    for n, f in enumerate(fields, 1):
        recs = replay_labelled(
            paths, dataclasses.replace(spec, ope_field=f), labels, workers=workers
        )
        out += [dataclasses.replace(r, history=None) for r in recs]
        print(f"[{n}/{len(fields)}] sensitivity: ranked by {f}", file=sys.stderr)
    print(f"sensitivity replays in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def _from_records(
    from_json: Path, strats: list[str] | None, budget: list[int] | None
) -> tuple[list[ReplayRecord], list[str], tuple[int, ...], tuple[int, ...]]:
    """``(records, strategies, seeds, budgets)`` of ``--from-json``, kept to the asked ones."""
    records = _load_records(from_json)
    if strats is not None:
        records = [r for r in records if r.strategy in strats]
        missing = [s for s in strats if s not in {r.strategy for r in records}]
        if missing:
            raise O2OError(f"--from-json {from_json}: no records of {', '.join(missing)}")
    strats = list(dict.fromkeys(r.strategy for r in records))
    _known(strats, str(from_json))
    seed_list = tuple(sorted({int(r.seed) for r in records}))
    present = sorted({int(r.budget) for r in records})
    for b in budget or []:
        if b not in present:
            raise O2OError(
                f"--from-json {from_json}: no records at budget {b}; "
                f"they have {', '.join(map(str, present))}"
            )
    table_budgets = tuple(budget) if budget else tuple(present)
    return records, strats, seed_list, table_budgets


def _check_baselines(base: list[str] | None, strats: list[str]) -> list[str]:
    """The baselines (default: those of :data:`DEFAULT_BASELINES` replayed), each replayed."""
    if base is None:
        base = [b for b in DEFAULT_BASELINES if b in strats]
    for y in base:
        if y not in strats:
            raise O2OError(
                f"baseline {y!r} is not among the strategies ({', '.join(strats)}); "
                "add it to --strategies or change --baselines"
            )
    return base


def _load_banks(
    bank_paths: list[Path], spec: Any, from_json: Path | None, records: list[ReplayRecord]
) -> list[Any]:
    """The banks, loaded and checked against ``spec`` (and the records) before any work."""
    from o2o_select.core.bank import load_bank
    from o2o_select.experiments.compare import bank_labels
    from o2o_select.experiments.replay import check_bank_for, rank_by

    bank_labels(bank_paths)  # one file given twice: refused before any work
    loaded = [load_bank(str(p)) for p in bank_paths]
    for bank in loaded:  # fail before any work
        ranked = rank_by(bank, spec.ope_field)
        if from_json is None:
            for n_budget in spec.budgets:
                check_bank_for(ranked, n_budget, spec.strategies)
    if from_json is not None and loaded:
        have = {r.bank for r in records}
        given = set(bank_labels(bank_paths).values())
        if have != given:
            raise O2OError(
                f"--from-json {from_json}: its records are of {', '.join(sorted(have))}, "
                f"the banks given are {', '.join(sorted(given))}"
            )
    return loaded


def _replay(
    loaded: list[Any], spec: Any, workers: int | None, include_main: bool
) -> tuple[list[ReplayRecord], list[ReplayRecord]]:
    """``(records, sweep)`` replayed on the banks, with progress and timing on stderr."""
    from o2o_select.experiments.compare import bank_labels, replay_with_sweep

    t0 = time.perf_counter()
    main_recs, sweep = replay_with_sweep(
        loaded,
        spec,
        workers=workers,
        progress=_replay_progress(len(loaded)),
        include_main=include_main,
        labels=bank_labels([str(b.path) for b in loaded]),
    )
    runs = {(r.bank, r.budget, r.strategy, r.seed) for r in [*main_recs, *sweep]}
    print(f"replayed {len(runs)} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return main_recs, sweep


def _replay_argv(
    bank_paths: list[Path],
    budget: list[int] | None,
    from_json: Path | None,
    seeds: int,
    strats: list[str],
    base: list[str],
    reps: int,
    bootstrap_seed: int,
) -> list[str]:
    """The command line's banks, budgets, seeds or records, strategies and bootstrap."""
    argv = ["o2o", "compare", *map(str, bank_paths)]
    if budget:
        argv += ["--budget", *map(str, budget)]
    if from_json is not None:
        argv += ["--from-json", str(from_json)]
    else:
        argv += ["--seeds", str(seeds)]
    argv += ["--strategies", *strats]
    if base:
        argv += ["--baselines", ",".join(base)]
    argv += ["--reps", str(reps), "--bootstrap-seed", str(bootstrap_seed)]
    return argv


def _forecast_argv(ours: Any, ope_field: str) -> list[str]:
    """The forecast options (of ``ours``, an ``OursConfig``) and ``--ope-field`` that differ
    from their defaults, as argv."""
    settings = ForecastSettings.of(ours)
    argv: list[str] = []
    for o in FORECAST_OPTIONS.values():
        v = getattr(settings, o.key)
        if v == getattr(FORECAST, o.key):
            continue
        if isinstance(v, bool):  # --standardize/--raw-series
            on, off = o.flags[0].split("/")
            argv.append(on if v else off)
        else:
            argv += [o.flags[0], str(v)]
    if ope_field != "ope":
        argv += ["--ope-field", ope_field]
    return argv


@app.command("compare")
def compare_cmd(
    banks: _BanksArg = None,
    budget: _BudgetOpt = None,
    seeds: _SeedsOpt = 4,
    strategies: _StrategiesOpt = None,
    baselines: _BaselinesOpt = None,
    out: _OutOpt = None,
    from_json: _FromJsonOpt = None,
    reps: _RepsOpt = 2000,
    bootstrap_seed: _BootstrapSeedOpt = 0,
    model: ModelOpt = FORECAST.model,
    simulations: SimulationsOpt = FORECAST.simulations,
    quantile: QuantileOpt = FORECAST.quantile,
    pseudo: PseudoOpt = FORECAST.pseudo_observations,
    max_root: MaxRootOpt = FORECAST.max_root,
    unfittable: UnfittableOpt = FORECAST.unfittable,
    standardize: StandardizeOpt = FORECAST.standardize,
    workers: WorkersOpt = None,
    ope_field: OpeFieldOpt = "ope",
    sensitivity: _SensitivityOpt = None,
    sensitivity_draws: _SensitivityDrawsOpt = 3,
) -> None:
    """Compare strategies with IQM, bootstrap CIs, probability of improvement and profiles."""
    from o2o_select.experiments.compare import compare_report
    from o2o_select.experiments.replay import ReplaySpec

    bank_paths = list(banks or [])
    _check_options(bank_paths, budget, seeds, reps, bootstrap_seed, workers, from_json)
    strats = _known(_split_strategies(strategies), "--strategies") if strategies else None
    base = _known(_split_strategies(baselines), "--baselines") if baselines else None
    sens_fields = _sensitivity_fields(sensitivity, sensitivity_draws, bank_paths, ope_field)

    records: list[ReplayRecord] = []
    if from_json is not None:
        records, strats, seed_list, table_budgets = _from_records(from_json, strats, budget)
    else:
        strats = strats or list(DEFAULT_STRATEGIES)
        seed_list = tuple(range(seeds))
        table_budgets = tuple(budget or ())
    base = _check_baselines(base, strats)

    spec = ReplaySpec(
        budgets=table_budgets,
        seeds=seed_list,
        strategies=tuple(strats),
        ours=forecast_settings(
            model, simulations, quantile, pseudo, max_root, unfittable, standardize
        ),
        ope_field=ope_field,
    )
    loaded = _load_banks(bank_paths, spec, from_json, records)
    if sensitivity is not None:
        from o2o_select.experiments.sensitivity import estimate_fields

        sens_fields += [f for f in estimate_fields(loaded) if f != ope_field]

    sweep = None
    if loaded:
        main_recs, sweep = _replay(loaded, spec, workers, include_main=from_json is None)
        if from_json is None:
            records = main_recs
    summary = None
    if sens_fields:
        from o2o_select.experiments.sensitivity import sensitivity_summary

        sens = _sensitivity(loaded, spec, sens_fields, workers)
        main = [r for r in records if int(r.budget) in spec.budgets]
        summary = sensitivity_summary([*main, *sens], spec.budgets)

    out_dir = out or Path("runs") / f"compare-{time.strftime('%Y%m%d-%H%M%S')}"
    argv = _replay_argv(bank_paths, budget, from_json, seeds, strats, base, reps, bootstrap_seed)
    argv += _forecast_argv(spec.ours, ope_field)
    if sensitivity is not None:
        argv += ["--sensitivity", sensitivity, "--sensitivity-draws", str(sensitivity_draws)]
    argv += ["--out", str(out_dir)]
    report = compare_report(
        records,
        out_dir,
        baselines=base,
        budgets=spec.budgets,
        seed=bootstrap_seed,
        sweep=sweep,
        reps=reps,
        command=shlex.join(argv),
        sensitivity=summary,
    )
    figures = [f for f in ("score_vs_budget.png", "performance_profile.png", "score_vs_rho.png")
               if (out_dir / f).is_file()]  # fmt: skip
    print(
        f"wrote {report} (+ compare.json, records.json, {', '.join(figures)})",
        file=sys.stderr,
    )
    print(report)

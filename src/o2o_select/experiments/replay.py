"""Replay strategies on recorded curve banks and aggregate the paper's scores.

One :class:`~o2o_select.experiments.records.ReplayRecord` per (bank, budget,
strategy, seed).  Strategies replayed on the
same (bank, seed) share common random numbers: each gets a generator seeded
identically from the seed and the bank's file name, so paired comparisons
are not blurred by evaluation-draw noise.
"""

from __future__ import annotations

import copy
import dataclasses
import gzip
import hashlib
import json
import math
import os
import time
import warnings
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank import BankArena, BankError, CurveBank, load_bank
from o2o_select.core.errors import (
    BudgetError,
    ForecastFallbackWarning,
    O2OError,
    ReplayCacheWarning,
)
from o2o_select.core.fsutil import (
    atomic_write_bytes,
    check_sha256,
    gunzip_capped,
    read_input_bytes,
    record_sha256,
)
from o2o_select.core.jsonutil import load_json_text
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import (
    PAPER_ORDER,
    STRATEGIES,
    OursConfig,
    Strategy,
    deployments,
    make_strategy,
    run_strategy,
    step_to_dict,
)
from o2o_select.experiments.records import ReplayRecord, Selection, records_to_json


@dataclass(frozen=True)
class ReplaySpec:
    """What to replay: budgets, seeds, strategies and Algorithm 1's settings."""

    budgets: tuple[int, ...]
    seeds: tuple[int, ...]
    strategies: tuple[str, ...] = PAPER_ORDER
    ours: OursConfig = field(default_factory=OursConfig)
    #: What ranks the pool: ``ope`` (the format's field), an extra numeric field
    #: such as ``fqe`` or ``critic`` (banks built by ``o2o bank build`` store
    #: both), ``estimates.NAME``, the true ``v0`` or ``v0@RHO#DRAW`` (true values
    #: degraded to rank correlation RHO; :mod:`o2o_select.experiments.sensitivity`).
    ope_field: str = "ope"
    #: Named variants: label -> (registry name, config), usable in ``strategies``
    #: (e.g. ``"halving/s4": ("halving", HalvingConfig(shortlist=4))``).
    variants: dict[str, tuple[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from o2o_select.experiments.sensitivity import parse_ranking

        parse_ranking(self.ope_field)  # a malformed ranking, refused before any bank is read
        for label, (name, _) in self.variants.items():
            if name not in STRATEGIES:
                raise O2OError(
                    f"variant {label!r}: unknown strategy {name!r}; "
                    f"choose from {', '.join(STRATEGIES)}"
                )
        for s in self.strategies:
            if s not in STRATEGIES and s not in self.variants:
                raise O2OError(f"unknown strategy {s!r}; choose from {', '.join(STRATEGIES)}")
        if not self.budgets:
            raise O2OError("give at least one --budget")
        if not self.seeds:
            raise O2OError("give at least one seed")
        for b in self.budgets:
            if b <= 0:
                raise BudgetError(f"budget must be a positive integer, got {b}")


def replay_seed(seed: int, bank_name: str, stream: int = 0) -> np.random.Generator:
    """The generator for (seed, bank): identical for every strategy.

    ``stream`` 0 drives the arena's evaluation draws, 1 the strategy's own
    randomness (forecast simulations).
    """
    return np.random.default_rng([int(seed), zlib.crc32(bank_name.encode()), stream])


def check_bank_for(
    bank: CurveBank,
    budget: int,
    strategies: Sequence[str],
    variants: dict[str, tuple[str, Any]] | None = None,
) -> None:
    """Refuse a (bank, budget) pair that the format or a strategy cannot use."""
    where = bank.path or bank.env
    bank.check_budget(budget)
    for s in strategies:
        name = (variants or {}).get(s, (s, None))[0]
        msg = STRATEGIES[name].budget_shortfall(
            budget, bank.finetune_steps, bank.eval_steps, len(bank.candidates), label=s
        )
        if msg is not None:
            raise BudgetError(f"{where}: {msg}")
        if "probe_actions" in STRATEGIES[name].needs and any(
            "probe_actions" not in c.extra for c in bank.candidates
        ):
            raise BankError(
                f"{where}: strategy {s!r} needs probe_actions (greedy actions on dataset "
                "states), which this bank does not record"
            )


def _strategy(label: str, spec: ReplaySpec) -> Strategy:
    if label in spec.variants:
        name, config = spec.variants[label]
        return make_strategy(name, config=config)
    return (
        make_strategy(label, config=spec.ours)
        if STRATEGIES[label].takes_forecast_config
        else make_strategy(label)
    )


def rank_by(bank: CurveBank, field_name: str) -> CurveBank:
    """``bank`` with each candidate's ``ope`` replaced by the ranking ``field_name``.

    ``field_name`` is a ranking's text (:func:`~o2o_select.experiments.sensitivity.parse_ranking`):
    ``ope``, another candidate field (``fqe``, ``critic``), ``estimates.NAME``,
    ``v0`` or ``v0@RHO#DRAW``.

    Raises
    ------
    O2OError, BankError
        One line naming the field: a malformed ranking, a candidate without
        it, a bank without ``estimates`` or without the named estimate.
    """
    from o2o_select.experiments.sensitivity import parse_ranking, ranking_scores

    ranking = parse_ranking(field_name)
    name = Path(bank.path).name if bank.path else f"{bank.env}-{bank.dataset}"
    scores = ranking_scores(bank, ranking, name)
    if field_name == "ope":
        return bank
    ranked = copy.copy(bank)
    ranked.candidates = []
    for c, v in zip(bank.candidates, scores, strict=True):
        cc = copy.copy(c)
        cc.ope = float(v)
        ranked.candidates.append(cc)
    return ranked


def replay_bank(bank: CurveBank, spec: ReplaySpec) -> list[ReplayRecord]:
    """Replay every (budget, strategy, seed) of ``spec`` on one bank (with histories)."""
    name = Path(bank.path).name if bank.path else f"{bank.env}-{bank.dataset}"
    from o2o_select.experiments.sensitivity import spearman, true_v0

    bank = rank_by(bank, spec.ope_field)
    rho = spearman([c.ope for c in bank.candidates], true_v0(bank))  # recorded with each run
    records = []
    for budget in spec.budgets:
        check_bank_for(bank, budget, spec.strategies, spec.variants)
        oracle = bank.oracle_value(budget)
        for strat in spec.strategies:
            for seed in spec.seeds:
                arena = BankArena(bank, BudgetLedger(budget), replay_seed(seed, name))
                with warnings.catch_warnings():
                    # Fallbacks are recorded per iteration in the history.
                    warnings.simplefilter("ignore", ForecastFallbackWarning)
                    res = run_strategy(_strategy(strat, spec), arena, replay_seed(seed, name, 1))
                if res.spent > budget:  # pragma: no cover - the ledger forbids it
                    raise RuntimeError(f"{strat} spent {res.spent} > {budget}")
                value = bank.true_value(res.candidate, res.checkpoint)
                records.append(
                    ReplayRecord(
                        bank=name,
                        env=bank.env,
                        dataset=bank.dataset,
                        bank_seed=bank.seed,
                        strategy=strat,
                        seed=seed,
                        budget=budget,
                        score=bank.normalised_score(value, budget),
                        value=value,
                        oracle_value=oracle,
                        estimate=res.estimate,
                        selected=Selection(res.name, res.checkpoint),
                        spent=res.spent,
                        ranking=spec.ope_field,
                        ranking_rho=None if math.isnan(rho) else rho,
                        deployments=deployments(res.history),
                        history=tuple(step_to_dict(h) for h in res.history),
                    )
                )
    return records


def _replay_path(path: str, spec: ReplaySpec) -> list[ReplayRecord]:
    return replay_bank(load_bank(path), spec)


def _check_banks(paths: Sequence[str], spec: ReplaySpec) -> None:
    """Load each bank and check it can be replayed at every budget of ``spec`` (one-line errors)."""
    for p in paths:
        bank = rank_by(load_bank(p), spec.ope_field)
        for b in spec.budgets:
            check_bank_for(bank, b, spec.strategies, spec.variants)


def replay(
    paths: Sequence[str],
    spec: ReplaySpec,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """:func:`replay_runs`' records as JSON objects (what ``o2o replay --json`` writes).

    For scripts that keep or hash the records as JSON; the experiment layer
    reads the typed records of :func:`replay_runs`.
    """
    return records_to_json(replay_runs(paths, spec, workers, progress))


def replay_runs(
    paths: Sequence[str],
    spec: ReplaySpec,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[ReplayRecord]:
    """Replay ``spec`` on every bank in ``paths``; banks run in parallel processes.

    Banks are loaded and checked up front, so a bad file or a bank too short
    for a budget fails before any work starts.

    Returns
    -------
    list of ReplayRecord
        Per bank (in the order of ``paths``), per budget, strategy and seed,
        each with its ``history``.
    """
    if not paths:
        raise O2OError("give at least one curve bank")
    _check_banks(paths, spec)
    workers = workers or min(len(paths), os.cpu_count() or 1)
    out: list[ReplayRecord] = []
    if workers <= 1 or len(paths) == 1:
        for p in paths:
            out.extend(_replay_path(p, spec))
            if progress:
                progress(p)
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for p, recs in zip(paths, pool.map(_replay_path, paths, [spec] * len(paths)), strict=True):
            out.extend(recs)
            if progress:
                progress(p)
    return out


# -- replays kept between runs ------------------------------------------------------------------
def code_fingerprint() -> str:
    """Hash of what a replay's numbers depend on besides its bank and spec.

    The decision core's sources (banks, strategies, forecasts; not its
    file-writing helpers), this module's and the strategy grids', and the
    versions of the numeric libraries the forecasts and kernels call.  The
    rest of the experiment layer (pipeline, reports) is left out so that
    editing it keeps the saved replays.
    """
    import importlib.metadata

    import o2o_select

    root = Path(o2o_select.__file__).parent
    h = hashlib.sha256()
    files = [*(root / "core").rglob("*.py"), root / "experiments" / "replay.py"]
    files.append(root / "experiments" / "sensitivity.py")  # the rankings replay uses
    files.append(root / "experiments" / "strategy_cv.py")
    # The alias's target is part of the spec's fingerprint instead, where a spec uses it,
    # so naming a new recommended strategy keeps every other saved replay.
    files.remove(root / "core" / "strategies" / "recommended.py")
    # How files are written (permissions, fsync) changes no replayed number.
    files.remove(root / "core" / "fsutil.py")
    for f in sorted(files):
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
    for lib in ("numpy", "scipy", "arch", "scikit-learn"):
        try:
            h.update(f"{lib}=={importlib.metadata.version(lib)};".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{lib} absent;".encode())
    return h.hexdigest()


def spec_fingerprint(spec: ReplaySpec) -> str:
    """Hash of everything in ``spec`` (config dataclasses by their repr).

    ``recommended``, where a spec replays it, counts as the strategy and
    settings it names now.
    """
    from o2o_select.core.strategies import RECOMMENDED, RECOMMENDED_CONFIG

    d = {
        "recommended": (
            [RECOMMENDED, repr(RECOMMENDED_CONFIG)]
            if "recommended" in [*spec.strategies, *(n for n, _ in spec.variants.values())]
            else None
        ),
        "budgets": list(spec.budgets),
        "seeds": list(spec.seeds),
        "strategies": list(spec.strategies),
        "ours": repr(spec.ours),
        "ope_field": spec.ope_field,
        "variants": {k: [n, repr(c)] for k, (n, c) in sorted(spec.variants.items())},
    }
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class BankReplay:
    """One bank's replay records (without their per-iteration ``history``)."""

    path: str
    records: list[ReplayRecord]
    wall_s: float
    reused: bool


def replay_cached(
    jobs: Sequence[tuple[ReplaySpec, Sequence[str]]],
    cache: str | Path,
    fresh: bool = False,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[BankReplay]:
    """Replay each (spec, banks) job, reusing the banks' replays saved in ``cache``.

    A bank's saved replay is reused only when its file (sha256), its spec and
    :func:`code_fingerprint` are all unchanged; the others are replayed (banks
    in parallel processes) and the cache (gzipped JSON) is rewritten after
    each bank, so an interrupted run loses no finished bank (nor the saved
    replays of banks it had not reached); when the call completes the cache
    keeps only its own banks.  ``fresh`` replays everything.  ``progress`` is
    called with each replayed bank's path.
    """
    cache = Path(cache)
    cache.parent.mkdir(parents=True, exist_ok=True)
    code = code_fingerprint()
    saved: dict[str, Any] = {}
    if cache.exists() and not fresh:
        saved = _read_cache(cache)
    keep: dict[str, Any] = {}
    out: dict[str, BankReplay] = {}
    todo: list[tuple[str, str, ReplaySpec]] = []
    order: list[str] = []
    for spec, paths in jobs:
        sf = spec_fingerprint(spec)
        for p in paths:
            sha = hashlib.sha256(Path(p).read_bytes()).hexdigest()
            key = hashlib.sha256(f"{sha}:{sf}:{code}".encode()).hexdigest()
            order.append(key)
            e = saved.get(key)
            got = _saved_records(e, cache)
            if got is not None:
                keep[key] = e
                out[key] = BankReplay(p, got[0], got[1], True)
            else:
                todo.append((key, p, spec))
    for _, p, spec in todo:  # every bad bank fails before any work starts
        _check_banks([p], spec)

    def finish(key: str, p: str, recs: list[ReplayRecord], wall: float) -> None:
        recs = [dataclasses.replace(r, history=None) for r in recs]
        keep[key] = {"path": p, "records": records_to_json(recs), "wall_s": wall}
        out[key] = BankReplay(p, recs, wall, False)
        _write_cache(cache, {**saved, **keep})
        if progress:
            progress(p)

    workers = workers or min(len(todo), os.cpu_count() or 1)
    if workers <= 1 or len(todo) <= 1:
        for key, p, spec in todo:
            t0 = time.perf_counter()
            finish(key, p, _replay_path(p, spec), time.perf_counter() - t0)
    elif todo:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = {pool.submit(_timed_replay, p, spec): (key, p) for key, p, spec in todo}
            for fut in as_completed(futs):
                key, p = futs[fut]
                recs, wall = fut.result()
                finish(key, p, recs, wall)
    if todo or set(saved) != set(keep):
        _write_cache(cache, keep)
    return [out[k] for k in order]


def _read_cache(cache: Path) -> dict[str, Any]:
    """The saved replays of ``cache``; ``{}`` (replay them) where they cannot be trusted.

    That is a file changed since it was written (its sha256 sidecar differs or is
    missing: warned, so an edited record never reaches a table), unreadable, too
    large once expanded, or of an older layout.
    """
    try:
        check_sha256(cache, required=True)
        doc = load_json_text(gunzip_capped(read_input_bytes(cache), str(cache)), str(cache))
    except O2OError as e:
        warnings.warn(f"{e}; its banks are replayed again", ReplayCacheWarning, stacklevel=3)
        return {}
    saved = doc.get("banks") if isinstance(doc, dict) else None
    return saved if isinstance(saved, dict) else {}


def _saved_records(entry: Any, cache: Path) -> tuple[list[ReplayRecord], float] | None:
    """The records and wall time of one bank's cache entry; ``None`` (replay it) if malformed."""
    if not isinstance(entry, dict) or not isinstance(entry.get("records"), list):
        return None
    try:
        wall = float(entry["wall_s"])
        recs = [
            ReplayRecord.from_dict(r, f"{cache}: record {k}")
            for k, r in enumerate(entry["records"])
        ]
    except (O2OError, KeyError, TypeError, ValueError) as e:
        warnings.warn(f"{e}; its bank is replayed again", ReplayCacheWarning, stacklevel=4)
        return None
    return recs, wall


def _write_cache(path: Path, banks: dict[str, Any]) -> None:
    atomic_write_bytes(path, gzip.compress(json.dumps({"banks": banks}).encode()))
    record_sha256(path)


def _timed_replay(path: str, spec: ReplaySpec) -> tuple[list[ReplayRecord], float]:
    t0 = time.perf_counter()
    return _replay_path(path, spec), time.perf_counter() - t0

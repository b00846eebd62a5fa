"""The page's numbers: bootstrap aggregates, probability of improvement, profiles, the curve."""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from o2o_select.experiments import stats
from o2o_select.experiments.compare.records import is_oracle, score_grid
from o2o_select.experiments.records import ReplayRecord

#: Performance-profile thresholds (normalised score).
TAUS = np.linspace(0.0, 100.0, 101)

_AGGREGATES: dict[str, Callable[..., Any]] = {
    "mean": np.mean,
    "iqm": stats.iqm,
    "median": np.median,
}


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
            "n_banks": int(a.shape[1]),
            "n_seeds": int(a.shape[0]),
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
    sweep: Sequence[ReplayRecord], seed: int, reps: int, alpha: float
) -> dict[str, Any]:
    """Mean score with CI at each sweep point; x is the budget when all banks share it."""
    use_k = bool(sweep) and all(r.iterations is not None for r in sweep)
    key = "iterations" if use_k else "budget"
    points: list[dict[str, Any]] = []
    for x in sorted({getattr(r, key) for r in sweep}):
        _, _, grid = score_grid(sweep, key, x)
        budgets = sorted({int(r.budget) for r in sweep if getattr(r, key) == x})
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


@dataclass(frozen=True)
class _Numbers:
    """The page's bootstrap numbers: per budget aggregates, improvement, profiles; the curve."""

    aggregates: dict[int, dict[str, dict[str, Any]]]
    poi: dict[int, dict[str, dict[str, dict[str, float]]]]
    profiles: dict[int, dict[str, dict[str, list[float]]]]
    curve: dict[str, Any]


def _numbers(
    recs: Sequence[ReplayRecord],
    sweep_recs: Sequence[ReplayRecord],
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

"""OPE estimates as a ranking: value bounds, the bounded score, and how far to trust it.

Pure math on arrays (no torch): :mod:`o2o_select.rl.ope` produces the numbers with
d3rlpy's FQE, this module turns them into a ranking and a confidence report.

Why a bound.  FQE regresses ``Q(s, a)`` on ``r + gamma * Q'(s', pi(s'))``.  When the
evaluated policy picks actions far from the dataset's, ``Q'`` is queried where it
was never fitted and the bootstrap can diverge: on the small pybullet suite FQE's
estimates for some ReBRAC and CalQL candidates grew from 3e2 to 8e5 with more
steps, for policies whose true return was 6-7, and the worst policies got the
largest estimates.  But any discounted value whose per-step rewards lie in
``[r_min, r_max]`` lies in ``[min(0, r_min) / (1 - gamma), max(0, r_max) / (1 -
gamma)]`` (the zero: an episode may terminate, after which nothing is earned), so
an estimate outside that range is not a value at all -- it is evidence that the
evaluation extrapolated.  :func:`bounded_score` keeps estimates inside the range
as they are and ranks every estimate outside it below all of them, the further
outside the lower.  This uses nothing but the dataset's rewards and ``gamma``.

Confidence.  :func:`ranking_confidence` bootstraps the initial states (paired across
candidates, since every candidate is evaluated on the same states) and, when FQE
was run as an ensemble, the members, and reports per candidate an interval and,
for the ranking, the probability that the top pick stays the top pick
(:class:`OPEConfidence`).  Initial-state resampling alone measures only sampling
error, not FQE's model error; the report says which sources it used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError, OPEConfidenceWarning


def value_bounds(r_min: float, r_max: float, gamma: float) -> tuple[float, float]:
    """The range of every discounted value with per-step rewards in ``[r_min, r_max]``.

    ``V = sum_t gamma^t r_t`` over an episode that may terminate at any step, so
    ``min(0, r_min) / (1 - gamma) <= V <= max(0, r_max) / (1 - gamma)``.

    Raises
    ------
    O2OError
        If ``gamma`` is not in ``[0, 1)`` or the rewards are not finite with
        ``r_min <= r_max``.
    """
    if not (np.isfinite(r_min) and np.isfinite(r_max)) or r_min > r_max:
        raise O2OError(f"reward range [{r_min}, {r_max}] is not a finite interval")
    if not 0.0 <= gamma < 1.0:
        raise O2OError(f"gamma must be in [0, 1) for a value bound, got {gamma}")
    h = 1.0 / (1.0 - gamma)
    return min(0.0, float(r_min)) * h, max(0.0, float(r_max)) * h


def bounded_score(estimate: float, lo: float, hi: float) -> float:
    """An estimate as a ranking score: itself inside ``[lo, hi]``, below ``lo`` outside it.

    ``score = e`` if ``lo <= e <= hi``, else ``lo - d`` with ``d > 0`` the distance
    from ``e`` to the interval, so every out-of-range estimate ranks below every
    in-range one and a larger violation ranks lower (module docstring).
    Non-finite estimates score ``-inf``.
    """
    if not np.isfinite(estimate):
        return float("-inf")
    if lo <= estimate <= hi:
        return float(estimate)
    d = lo - estimate if estimate < lo else estimate - hi
    return float(lo - d)


def spearman(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """Spearman's rank correlation (average ranks for ties); ``nan`` if either is constant."""
    from scipy.stats import spearmanr

    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise O2OError(f"spearman needs two equal-length series of >= 2, got {a.shape}, {b.shape}")
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


@dataclass(frozen=True)
class CandidateConfidence:
    """One candidate's line of the confidence report.

    ``interval`` is the 2.5-97.5 % bootstrap interval of its (unbounded) estimate;
    ``p_top`` the probability that it is the top pick under resampling.
    """

    name: str
    estimate: float
    score: float
    interval: tuple[float, float]
    in_range: bool
    p_top: float


@dataclass(frozen=True)
class OPEConfidence:
    """How far an OPE ranking can be trusted (:func:`ranking_confidence`).

    ``p_top_stable`` is the probability that the top pick stays the top pick when
    initial states (and ensemble members, ``sources``) are resampled;
    ``n_out_of_range`` counts candidates whose estimate lies outside the attainable
    ``bounds``; ``warnings`` are one-line reasons not to trust the ranking (empty:
    nothing found).
    """

    candidates: tuple[CandidateConfidence, ...]
    top: str
    p_top_stable: float
    bounds: tuple[float, float]
    n_out_of_range: int
    sources: tuple[str, ...]
    resamples: int
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def trusted(self) -> bool:
        """No warning was raised."""
        return not self.warnings

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (strict JSON: every number finite)."""
        return {
            "top": self.top,
            "p_top_stable": self.p_top_stable,
            "bounds": list(self.bounds),
            "n_out_of_range": self.n_out_of_range,
            "sources": list(self.sources),
            "resamples": self.resamples,
            "warnings": list(self.warnings),
            "candidates": [
                {
                    "name": c.name,
                    "estimate": c.estimate,
                    "score": c.score,
                    "interval": list(c.interval),
                    "in_range": c.in_range,
                    "p_top": c.p_top,
                }
                for c in self.candidates
            ],
        }


#: Below this probability that the top pick survives resampling, the ranking is flagged.
MIN_P_TOP = 0.5


def ranking_confidence(
    names: Sequence[str],
    values: Sequence[np.ndarray],
    bounds: tuple[float, float],
    *,
    resamples: int = 1000,
    seed: int = 0,
    min_p_top: float = MIN_P_TOP,
    bounded: bool = True,
) -> OPEConfidence:
    """Bootstrap confidence of a ranking by bounded mean initial-state values.

    Parameters
    ----------
    names
        Candidate names, in pool order.
    values
        Per candidate an array of shape ``(M, S)``: ``M`` ensemble members' values
        ``Q(s0, pi(s0))`` at the same ``S`` initial states (``M = 1`` for a single
        FQE).  A candidate's estimate is the mean over members and states.
    bounds
        The attainable value range (:func:`value_bounds`).
    resamples
        Bootstrap draws; each draws ``S`` initial states with replacement (the
        same for every candidate) and, for ``M > 1``, one member per candidate.
    seed
        Seed of the resampling.
    min_p_top
        A top pick that survives fewer resamples than this raises a warning.
    bounded
        Rank by :func:`bounded_score` (``True``) or by the raw estimate.

    Returns
    -------
    OPEConfidence
    """
    if len(names) != len(values) or len(names) < 1:
        raise O2OError(f"{len(names)} names for {len(values)} value arrays")
    arrs = [np.atleast_2d(np.asarray(v, dtype=float)) for v in values]
    n_states = arrs[0].shape[1]
    if any(a.ndim != 2 or a.shape[1] != n_states or a.shape[0] < 1 for a in arrs):
        raise O2OError("every candidate needs an (M, S) array over the same S initial states")
    if any(not np.all(np.isfinite(a)) for a in arrs):
        bad = next(n for n, a in zip(names, arrs, strict=True) if not np.all(np.isfinite(a)))
        raise O2OError(f"candidate {bad!r}: non-finite OPE values")
    if resamples < 1:
        raise O2OError(f"resamples must be >= 1, got {resamples}")
    lo, hi = bounds
    rng = np.random.default_rng(seed)
    k = len(arrs)
    est = np.array([a.mean() for a in arrs])

    def to_score(e: np.ndarray) -> np.ndarray:
        if not bounded:
            return np.asarray(e, dtype=float)
        return np.vectorize(lambda x: bounded_score(float(x), lo, hi))(e)

    score = to_score(est)
    top = int(np.argmax(score))
    draws = np.empty((resamples, k))
    for b in range(resamples):
        idx = rng.integers(0, n_states, n_states)
        for c, a in enumerate(arrs):
            m = int(rng.integers(0, a.shape[0])) if a.shape[0] > 1 else 0
            draws[b, c] = a[m, idx].mean()
    tops = np.argmax(to_score(draws), axis=1)
    p_top = np.bincount(tops, minlength=k) / resamples
    cands = tuple(
        CandidateConfidence(
            name=str(names[c]),
            estimate=float(est[c]),
            score=float(score[c]),
            interval=(
                float(np.percentile(draws[:, c], 2.5)),
                float(np.percentile(draws[:, c], 97.5)),
            ),
            in_range=bool(lo <= est[c] <= hi),
            p_top=float(p_top[c]),
        )
        for c in range(k)
    )
    n_out = sum(not c.in_range for c in cands)
    warns: list[str] = []
    if n_out:
        how = "they are ranked last" if bounded else "ranking by the raw estimate trusts them"
        warns.append(
            f"{n_out} of {k} estimates lie outside the attainable range "
            f"[{lo:.4g}, {hi:.4g}] (the evaluation extrapolated; {how})"
        )
    if p_top[top] < min_p_top:
        warns.append(
            f"the top pick {names[top]!r} stays on top in only {p_top[top]:.0%} of resamples"
        )
    if n_out == k:
        warns.append("no estimate is in range: the ranking says nothing")
    sources = ("initial states",) + (
        ("ensemble members",) if max(a.shape[0] for a in arrs) > 1 else ()
    )
    return OPEConfidence(
        candidates=cands,
        top=str(names[top]),
        p_top_stable=float(p_top[top]),
        bounds=(float(lo), float(hi)),
        n_out_of_range=n_out,
        sources=sources,
        resamples=resamples,
        warnings=tuple(warns),
    )


__all__ = [
    "MIN_P_TOP",
    "CandidateConfidence",
    "OPEConfidence",
    "OPEConfidenceWarning",
    "bounded_score",
    "ranking_confidence",
    "spearman",
    "value_bounds",
]

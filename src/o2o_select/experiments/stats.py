"""Aggregate statistics for comparing strategies, in the style of rliable.

Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical
Precipice" (NeurIPS 2021) recommend interval estimates over point estimates:
the interquartile mean (IQM), stratified-bootstrap confidence intervals,
probability of improvement and performance profiles.  These are small
hand-written numpy/scipy versions of those functions -- deliberately not a
dependency on the ``rliable`` package -- following its conventions:

* scores are a ``(num_runs, num_tasks)`` array, as rliable's
  ``score_dict`` values (``rliable/library.py``); here runs are replay seeds
  and tasks are curve banks (:func:`o2o_select.experiments.compare.score_grid`
  builds these arrays from replay records);
* the stratified bootstrap resamples runs with replacement *within* each
  task, keeping every task's weight fixed, and reports percentile intervals;
* aggregate statistics are taken over all ``num_runs * num_tasks`` scores
  (the IQM trims the middle 50 % of all runs, not of task means).

Internally the scores are handled task by task (the transpose); the
bootstrap's draws and the order in which scores are aggregated are those of
the ``(n_tasks, n_runs)`` layout this module had before it took rliable's,
so every interval it computes is unchanged.

Every random choice takes an explicit ``rng`` (a Generator or a seed).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy import stats as _sps

from o2o_select.core.errors import O2OError

__all__ = [
    "iqm",
    "nested_bootstrap_mean_ci",
    "percentile_interval",
    "performance_profile",
    "performance_profile_ci",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "stratified_bootstrap_ci",
    "stratified_resample",
]

Statistic = Callable[..., Any]


def iqm(x: Any, axis: int | None = None) -> Any:
    """Interquartile mean: the mean of the middle 50 % of the values.

    ``scipy.stats.trim_mean(x, 0.25)``: ``floor(n / 4)`` values are cut from
    each end of the sorted sample before averaging (rliable's definition).

    Parameters
    ----------
    x
        Scores, any shape.
    axis
        Axis along which to compute; ``None`` (default) flattens ``x`` first.

    Returns
    -------
    float or numpy.ndarray
        The IQM (a float when ``axis`` is ``None``).

    Examples
    --------
    >>> float(iqm([1, 2, 3, 4, 5, 6, 7, 8]))  # mean of 3, 4, 5, 6
    4.5
    """
    a = np.asarray(x, dtype=float)
    if axis is None:
        return float(_sps.trim_mean(a.ravel(), 0.25))
    return _sps.trim_mean(a, 0.25, axis=axis)


def _by_task(scores: Any, what: str = "scores") -> np.ndarray:
    """``scores`` (``(num_runs, num_tasks)``, rliable's layout), checked, as ``(tasks, runs)``."""
    a = np.asarray(scores, dtype=float)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise O2OError(
            f"{what} must be a non-empty (num_runs, num_tasks) array, got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise O2OError(f"{what} contain non-finite values")
    return a.T


def _generator(rng: np.random.Generator | int) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _check_alpha(alpha: float, reps: int) -> None:
    if not 0.0 < alpha < 1.0:
        raise O2OError(f"alpha must be in (0, 1), got {alpha}")
    if reps < 1:
        raise O2OError(f"reps must be >= 1, got {reps}")


def _resample_by_task(by_task: np.ndarray, reps: int, rng: np.random.Generator | int) -> np.ndarray:
    """``(reps, n_tasks, n_runs)`` replications of ``(n_tasks, n_runs)`` scores."""
    n_tasks, n_runs = by_task.shape
    idx = _generator(rng).integers(0, n_runs, size=(reps, n_tasks, n_runs))
    return by_task[np.arange(n_tasks)[None, :, None], idx]


def stratified_resample(scores: Any, reps: int, rng: np.random.Generator | int) -> np.ndarray:
    """Stratified bootstrap samples: runs drawn with replacement within each task.

    Parameters
    ----------
    scores
        ``(num_runs, num_tasks)`` array (rliable's layout).
    reps
        Number of bootstrap replications.
    rng
        Generator or seed.

    Returns
    -------
    numpy.ndarray
        ``(reps, num_runs, num_tasks)``: replication ``r`` holds, for each
        task (column), ``num_runs`` of that task's scores drawn with replacement.
    """
    return _resample_by_task(_by_task(scores), reps, rng).transpose(0, 2, 1)


def percentile_interval(samples: Any, alpha: float = 0.05) -> tuple[Any, Any]:
    """Percentile interval ``(q_{alpha/2}, q_{1-alpha/2})`` of bootstrap samples along axis 0.

    Parameters
    ----------
    samples
        Bootstrap replications of a statistic, replications on axis 0.
    alpha
        One minus the coverage (0.05: a 95 % interval).

    Returns
    -------
    tuple
        ``(lo, hi)``, floats for scalar statistics, arrays otherwise.
    """
    s = np.asarray(samples, dtype=float)
    lo, hi = np.percentile(s, [100 * alpha / 2, 100 * (1 - alpha / 2)], axis=0)
    if s.ndim == 1:
        return float(lo), float(hi)
    return lo, hi


def _vectorized(statistic: Statistic) -> bool:
    # As scipy.stats.bootstrap: a statistic with an ``axis`` parameter is
    # called once on all replications.
    try:
        return "axis" in inspect.signature(statistic).parameters
    except (TypeError, ValueError):
        return False


def _apply(statistic: Statistic, flat: np.ndarray, vectorized: bool) -> np.ndarray:
    """``statistic`` of each row of ``flat`` (``(reps, n)``)."""
    if vectorized:
        return np.asarray(statistic(flat, axis=-1), dtype=float)
    return np.array([float(statistic(row)) for row in flat])


def stratified_bootstrap_ci(
    scores: Any,
    statistic: Statistic,
    reps: int = 2000,
    alpha: float = 0.05,
    *,
    rng: np.random.Generator | int,
    vectorized: bool | None = None,
) -> tuple[float, float, float]:
    """Point estimate and stratified-bootstrap percentile CI of an aggregate statistic.

    Parameters
    ----------
    scores
        ``(num_runs, num_tasks)`` array (runs: replay seeds, tasks: banks).
    statistic
        Aggregate of a 1-D array of scores (e.g. ``np.mean``, :func:`iqm`,
        ``np.median``), applied to all ``num_runs * num_tasks`` scores.
    reps
        Bootstrap replications.
    alpha
        One minus the coverage (0.05: a 95 % interval).
    rng
        Generator or seed (keyword only, required).
    vectorized
        Whether ``statistic`` accepts ``axis=-1`` to handle all replications
        at once; by default, whether its signature has an ``axis`` parameter.

    Returns
    -------
    tuple of float
        ``(point, lo, hi)``: ``statistic`` of the observed scores and the
        ``alpha/2`` and ``1 - alpha/2`` percentiles of its bootstrap replications.

    Raises
    ------
    O2OError
        If ``scores`` is not a finite non-empty 2-D array, or ``alpha``/``reps``
        are out of range.
    """
    a = _by_task(scores)
    _check_alpha(alpha, reps)
    vec = _vectorized(statistic) if vectorized is None else vectorized
    point = float(statistic(a.ravel()))
    boot = _resample_by_task(a, reps, rng).reshape(reps, -1)
    lo, hi = percentile_interval(_apply(statistic, boot, vec), alpha)
    return point, lo, hi


def nested_bootstrap_mean_ci(
    groups: Sequence[Sequence[float]],
    reps: int = 2000,
    alpha: float = 0.05,
    *,
    rng: np.random.Generator | int,
) -> tuple[float, float, float]:
    """Mean of group means, with a two-level percentile-bootstrap CI.

    The point is ``(1/G) sum_g mean(groups[g])``: a table's overall row, a mean over its
    cells (groups: an env-dataset pair), each cell the mean of its banks (members: the
    pair's dataset seeds).  A replication draws ``G`` groups with replacement and, for
    each draw, that group's members with replacement (each draw on its own, so a group
    drawn twice is resampled twice).  Sampling groups alone would leave out how much a
    pair's value moves with its dataset; with one member per group it is the plain
    bootstrap over groups.  Written here because neither scipy nor rliable has a
    nested bootstrap.

    Parameters
    ----------
    groups
        ``G`` non-empty sequences of finite values.
    reps
        Bootstrap replications.
    alpha
        One minus the coverage (0.05: a 95 % interval).
    rng
        Generator or seed (keyword only, required).

    Returns
    -------
    tuple of float
        ``(point, lo, hi)``; ``lo`` and ``hi`` are ``nan`` when there is no spread to
        resample (one group of one value, or every value equal).

    Raises
    ------
    O2OError
        If there are no groups, a group is empty, a value is not finite, or ``alpha`` /
        ``reps`` are out of range.
    """
    _check_alpha(alpha, reps)
    gs = [np.asarray(g, dtype=float).ravel() for g in groups]
    if not gs:
        raise O2OError("nested bootstrap needs at least one group")
    for k, g in enumerate(gs):
        if g.size == 0:
            raise O2OError(f"nested bootstrap: group {k} is empty")
        if not np.all(np.isfinite(g)):
            raise O2OError(f"nested bootstrap: group {k} has a non-finite value")
    point = float(np.mean([g.mean() for g in gs]))
    if np.ptp(np.concatenate(gs)) == 0:  # one value, or all equal: nothing to resample
        return point, float("nan"), float("nan")
    gen = _generator(rng)
    n = len(gs)
    pick = gen.integers(0, n, size=(reps, n))  # (reps, slots): which group fills each slot
    # inner[g][r, j]: a resampled mean of group g for slot j of replication r.
    inner = np.stack(
        [g[gen.integers(0, g.size, size=(reps, n, g.size))].mean(axis=-1) for g in gs]
    )  # (groups, reps, slots)
    boot = inner[pick, np.arange(reps)[:, None], np.arange(n)[None, :]].mean(axis=1)
    lo, hi = percentile_interval(boot, alpha)
    return point, lo, hi


def _pairwise_gt(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mann-Whitney ``U / (n m)`` on the last axis: P(X > Y) with ties counting 1/2."""
    d = x[..., :, None] - y[..., None, :]
    return ((d > 0).sum(axis=(-2, -1)) + 0.5 * (d == 0).sum(axis=(-2, -1))) / (
        x.shape[-1] * y.shape[-1]
    )


def _pair(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` (``(n, num_tasks)``, ``(m, num_tasks)``) as ``(tasks, runs)`` arrays."""
    a, b = _by_task(x, "x"), _by_task(y, "y")
    if a.shape[0] != b.shape[0]:
        raise O2OError(
            f"x and y must have the same tasks (columns), got {a.shape[0]} and {b.shape[0]}"
        )
    return a, b


def probability_of_improvement(x: Any, y: Any) -> float:
    """Average probability that a run of X scores higher than a run of Y.

    For each task ``t``: ``P_t(X > Y) = U_t / (n m)``, the Mann-Whitney U
    statistic counting each pair ``(x_i, y_j)`` with ``x_i > y_j`` as 1 and a tie as
    1/2, over the ``n * m`` pairs; the result is the mean over tasks.

    Parameters
    ----------
    x, y
        ``(n, num_tasks)`` and ``(m, num_tasks)`` score arrays over the same
        tasks (rliable's layout: runs on rows).

    Returns
    -------
    float
        ``P(X > Y)`` in ``[0, 1]``; 0.5 means no difference.

    Examples
    --------
    >>> probability_of_improvement([[1], [2]], [[2], [0]])  # (0 + 1 + 0.5 + 1) / 4
    0.625
    """
    a, b = _pair(x, y)
    return _poi_by_task(a, b)


def _poi_by_task(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(_pairwise_gt(a, b)))


def probability_of_improvement_ci(
    x: Any,
    y: Any,
    reps: int = 2000,
    alpha: float = 0.05,
    *,
    rng: np.random.Generator | int,
) -> tuple[float, float, float]:
    """:func:`probability_of_improvement` with a stratified-bootstrap percentile CI.

    Each replication resamples the runs of ``x`` and of ``y`` independently
    with replacement within every task (as rliable does; any pairing of runs
    by seed is ignored).

    Parameters
    ----------
    x, y
        ``(n, num_tasks)`` and ``(m, num_tasks)`` score arrays over the same tasks.
    reps
        Bootstrap replications.
    alpha
        One minus the coverage.
    rng
        Generator or seed (keyword only, required).

    Returns
    -------
    tuple of float
        ``(point, lo, hi)``.
    """
    a, b = _pair(x, y)
    _check_alpha(alpha, reps)
    g = _generator(rng)
    bx, by = _resample_by_task(a, reps, g), _resample_by_task(b, reps, g)
    # One task at a time keeps the (reps, n, m) comparison array small.
    per_task = np.stack([_pairwise_gt(bx[:, t], by[:, t]) for t in range(a.shape[0])], axis=1)
    lo, hi = percentile_interval(per_task.mean(axis=1), alpha)
    return _poi_by_task(a, b), lo, hi


def performance_profile(scores: Any, taus: Sequence[float] | np.ndarray) -> np.ndarray:
    """Score distribution: the fraction of runs with score strictly above each ``tau``.

    Parameters
    ----------
    scores
        Scores, any shape (all runs of all tasks count equally).
    taus
        Thresholds.

    Returns
    -------
    numpy.ndarray
        ``len(taus)`` fractions in ``[0, 1]``, non-increasing in ``tau``.

    Examples
    --------
    >>> performance_profile([10, 20, 30, 40], [0, 20, 40]).tolist()
    [1.0, 0.5, 0.0]
    """
    s = np.asarray(scores, dtype=float).ravel()
    t = np.asarray(taus, dtype=float).ravel()
    if s.size == 0 or t.size == 0:
        raise O2OError("performance_profile needs at least one score and one threshold")
    return (s[None, :] > t.reshape(-1, 1)).mean(axis=1)


def performance_profile_ci(
    scores: Any,
    taus: Sequence[float] | np.ndarray,
    reps: int = 2000,
    alpha: float = 0.05,
    *,
    rng: np.random.Generator | int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`performance_profile` with pointwise stratified-bootstrap percentile CIs.

    Parameters
    ----------
    scores
        ``(num_runs, num_tasks)`` array.
    taus
        Thresholds.
    reps
        Bootstrap replications.
    alpha
        One minus the coverage.
    rng
        Generator or seed (keyword only, required).

    Returns
    -------
    tuple of numpy.ndarray
        ``(profile, lo, hi)``, each of length ``len(taus)``.
    """
    a = _by_task(scores)
    _check_alpha(alpha, reps)
    t = np.asarray(taus, dtype=float).ravel()
    if t.size == 0:
        raise O2OError("performance_profile_ci needs at least one threshold")
    boot = _resample_by_task(a, reps, rng).reshape(reps, -1)
    # One threshold at a time keeps memory at (reps, num_tasks * num_runs).
    frac = np.stack([(boot > tau).mean(axis=1) for tau in t], axis=1)  # (reps, n_taus)
    lo, hi = percentile_interval(frac, alpha)
    return performance_profile(a, t), np.asarray(lo), np.asarray(hi)

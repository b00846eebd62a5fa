"""The page's figures: score versus budget and performance profiles (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.fsutil import atomic_savefig
from o2o_select.experiments.compare.numbers import TAUS, _Numbers
from o2o_select.experiments.compare.records import is_oracle, plot_label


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


#: Fewest points of the score-versus-budget curve that make a figure: one point is a
#: column of dots, not a curve (the page's table gives its numbers).
MIN_CURVE_POINTS = 2


def score_vs_budget_figure(
    numbers: dict[str, Any], strategies: Sequence[str], title: str
) -> Any | None:
    """The score-versus-budget figure, or ``None`` where the curve has too few points.

    Parameters
    ----------
    numbers
        The curve (``compare.json``'s ``score_vs_budget``): ``x`` (``budget`` or
        ``iterations``) and ``points``, each with its ``budgets``, ``iterations``
        and per strategy ``point``, ``lo``, ``hi``.
    strategies
        The strategies to draw, each present at every point.
    title
        The axes' title.

    Returns
    -------
    matplotlib.figure.Figure or None
        One line (with markers) and CI band per strategy over the sweep's
        budgets (in K transitions) or iterations, the x-axis spanning them;
        ``None`` with fewer than :data:`MIN_CURVE_POINTS` points.
    """
    pts = numbers["points"]
    if len(pts) < MIN_CURVE_POINTS:
        return None
    fig, (ax,) = _figure(8, 4.8)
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
            label=plot_label(s) + (" (oracle)" if is_oracle(s) else ""),
            **st,
        )
        ax.fill_between(x, lo, hi, color=st["color"], alpha=0.18, linewidth=0)
    ax.set_xlabel(
        "online budget N (K transitions)"
        if by_budget
        else "budget in iterations k (N = k x (fine-tune + evaluation steps) per bank)"
    )
    ax.set_ylabel("normalised score (mean, 95% CI)")
    pad = 0.04 * float(x.max() - x.min())
    ax.set_xlim(float(x.min()) - pad, float(x.max()) + pad)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    return fig


def plot_score_vs_budget(
    numbers: dict[str, Any], strategies: Sequence[str], path: Path, title: str
) -> Path | None:
    """Draw :func:`score_vs_budget_figure` to ``path``; ``None`` (nothing written) without one.

    A stale figure at ``path`` from an earlier report is removed when there is none.
    """
    fig = score_vs_budget_figure(numbers, strategies, title)
    if fig is None:
        path.unlink(missing_ok=True)
        return None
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
            ax.plot(TAUS, p["point"], linewidth=1.6, label=plot_label(s), **st)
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


def _plots(
    out: Path, nums: _Numbers, curve_strats: Sequence[str], strategies: Sequence[str], shape: str
) -> bool:
    """Draw ``score_vs_budget.png`` (where the curve has points enough) and
    ``performance_profile.png`` into ``out``; whether the first was drawn."""
    curve = plot_score_vs_budget(
        nums.curve, curve_strats, out / "score_vs_budget.png", f"Score versus budget ({shape})"
    )
    plot_profiles(
        nums.profiles,
        strategies,
        out / "performance_profile.png",
        f"Performance profiles ({shape})",
    )
    return curve is not None

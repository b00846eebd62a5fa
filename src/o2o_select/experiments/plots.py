"""Figures (matplotlib, imported inside each function; Agg canvas, no pyplot state)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from o2o_select.core import escape
from o2o_select.core.bank import BankCandidate, CurveBank
from o2o_select.core.fsutil import atomic_savefig

_LINESTYLES = ("-", "--", "-.", ":")


def _family(c: BankCandidate) -> str:
    return c.algo or c.name.split("-")[0]


def _setting(c: BankCandidate) -> str:
    # Names like "IQL-bshalf-lrdefault" carry the setting after the family.
    fam = _family(c)
    if c.name.startswith(fam + "-") and len(c.name) > len(fam) + 1:
        return c.name[len(fam) + 1 :]
    return ", ".join(f"{k}={v}" for k, v in sorted(c.hparams.items())) or c.name


def plot_bank(
    bank: CurveBank,
    path: str | os.PathLike[str],
    budget: int | None = None,
) -> Path:
    """Plot every candidate's true value curve ``v^i_j``, in the style of the paper's Figure 2.

    One colour per algorithm family, one line style per hyperparameter
    setting, and a dashed line at the behaviour value ``v_B``.  With
    ``budget``, only checkpoints reachable within it are drawn and the oracle
    ``v*`` is marked.

    Parameters
    ----------
    bank
        The curve bank.
    path
        Output image file (format from its suffix, e.g. ``.png``).
    budget
        Online interaction budget ``N`` (transitions), optional.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    BankError
        If the bank is too short for ``budget``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    last = bank.n_checkpoints - 1
    if budget is not None:
        bank.check_budget(budget)
        last = bank.max_iterations(budget)
    x = [j * bank.finetune_steps / 1000 for j in range(last + 1)]

    fig = Figure(figsize=(10, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _draw_curves(ax, bank, x, last)
    if budget is not None:
        _mark_oracle(ax, bank, x, budget)
    ax.set_xlabel("online fine-tuning transitions (K)")
    ax.set_ylabel("mean return")
    ax.set_title(_bank_title(bank, budget))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    out = Path(path)
    atomic_savefig(fig, out, dpi=120)
    return out


def _draw_curves(ax: Any, bank: CurveBank, x: list[float], last: int) -> None:
    """Each candidate's curve to checkpoint ``last`` (colour: family, style: setting), and v_B."""
    values = bank.values()
    families = list(dict.fromkeys(_family(c) for c in bank.candidates))
    settings = list(dict.fromkeys(_setting(c) for c in bank.candidates))
    colours = {f: f"C{k % 10}" for k, f in enumerate(families)}
    styles = {s: _LINESTYLES[k % len(_LINESTYLES)] for k, s in enumerate(settings)}
    for i, c in enumerate(bank.candidates):
        ax.plot(
            x,
            values[i, : last + 1],
            color=colours[_family(c)],
            linestyle=styles[_setting(c)],
            linewidth=1.4,
            label=escape.plot_text(c.name),
        )
    ax.axhline(
        bank.behavior_value,
        color="black",
        linestyle="--",
        linewidth=1.0,
        label=r"behaviour value $\hat v_B$",
    )


def _mark_oracle(ax: Any, bank: CurveBank, x: list[float], budget: int) -> None:
    """A star at the oracle ``v*`` within ``budget``."""
    i, j, v = bank.oracle(budget)
    ax.plot(
        [x[j]],
        [v],
        marker="*",
        markersize=14,
        color="gold",
        markeredgecolor="black",
        linestyle="none",
        label=f"oracle $v^*$ ({escape.plot_text(bank.candidates[i].name)}, j={j})",
    )


def _bank_title(bank: CurveBank, budget: int | None) -> str:
    """The figure title: env and dataset (or the bank's file name), seed and budget."""
    title = f"{bank.env} {bank.dataset}".strip() or Path(bank.where).name
    if bank.seed is not None:
        title += f" (seed {bank.seed})"
    if budget is not None:
        title += f", budget {budget // 1000} K"
    return escape.plot_text(title)

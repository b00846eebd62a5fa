"""Figure of one ``ours`` run: what was fine-tuned when, its estimates and UCB bands."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from o2o_select.core.fsutil import atomic_savefig
from o2o_select.experiments.records import ReplayRecord


def plot_ours_timeline(bank: Any, record: ReplayRecord | dict[str, Any], path: str | Path) -> Path:
    """Draw the timeline of an ``ours`` replay record (with its history) or live-run summary.

    A live run's summary is a dictionary of ``env``, ``dataset``, ``budget``,
    ``history``, ``selected`` and ``behavior_value``
    (:func:`o2o_select.experiments.run_report.write_figures`).

    Top: each iteration's estimate (marker coloured by candidate), the
    candidate's true value at that checkpoint when ``bank`` is given (hollow
    marker), and the band from each estimate up to the max-UCB it was re-queued with;
    dotted lines are the per-step UCB forecasts.
    Bottom: which candidate was fine-tuned at each iteration.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if isinstance(record, ReplayRecord):
        record = record.to_dict()
    if not record.get("history"):
        raise ValueError("the timeline needs a record with its history")
    hist = record["history"]
    names = list(dict.fromkeys(h["candidate"] for h in hist))
    cmap = plt.get_cmap("tab20")
    colour = {n: cmap(k % 20) for k, n in enumerate(names)}
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    index = {c.name: k for k, c in enumerate(bank.candidates)} if bank is not None else {}
    for name in names:
        _plot_candidate(ax, bank, index, [h for h in hist if h["candidate"] == name], colour[name])
    _plot_forecasts(ax, hist, colour)
    _plot_references(ax, bank, record)
    ax.set_ylabel("value")
    ax.set_title(_title(bank, record))
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    _plot_schedule(ax2, hist, names, colour)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out, dpi=110)
    plt.close(fig)
    return out


def _plot_candidate(
    ax: Any, bank: Any, index: dict[str, int], own: list[dict[str, Any]], colour: Any
) -> None:
    """One candidate's estimates, true values (with a bank) and bands up to its max-UCBs."""
    name = own[0]["candidate"]
    its = [h["iteration"] for h in own]
    est = [h["estimate"] for h in own]
    ax.plot(its, est, "o-", color=colour, ms=7, lw=1, label=name)
    if bank is not None and name in index:
        ax.plot(
            its,
            [bank.true_value(index[name], h["checkpoint"]) for h in own],
            "o",
            mfc="none",
            color=colour,
            ms=11,
        )
    banded = [h for h in own if h.get("max_ucb") is not None]
    if banded:
        # The band: from the estimate up to the max-UCB it was re-queued with.
        ax.fill_between(
            [h["iteration"] for h in banded],
            [h["estimate"] for h in banded],
            [h["max_ucb"] for h in banded],
            color=colour,
            alpha=0.15,
            lw=0,
            step="mid",
        )
        ax.plot(
            [h["iteration"] for h in banded],
            [h["max_ucb"] for h in banded],
            "^",
            color=colour,
            ms=6,
        )


def _plot_forecasts(ax: Any, hist: list[dict[str, Any]], colour: dict[str, Any]) -> None:
    """Each iteration's per-step UCB forecasts, dotted, from the next iteration on."""
    for h in hist:
        if h.get("ucb"):
            xs = [h["iteration"] + 1 + k for k in range(len(h["ucb"]))]
            ax.plot(xs, h["ucb"], ":", color=colour[h["candidate"]], alpha=0.35, lw=1)


def _plot_references(ax: Any, bank: Any, record: dict[str, Any]) -> None:
    """The line of ``v_B`` (when known) and a star on the selected checkpoint's estimate."""
    vb = getattr(bank, "behavior_value", record.get("behavior_value"))
    if vb is not None:
        ax.axhline(vb, ls="--", color="grey", lw=1, label="$\\hat v_B$ (pseudo-observations)")
    sel = record.get("selected", {})
    for h in record["history"]:
        if h["candidate"] == sel.get("candidate") and h["checkpoint"] == sel.get("checkpoint"):
            ax.plot(h["iteration"], h["estimate"], "*", color="black", ms=16, label="selected")
            break


def _title(bank: Any, record: dict[str, Any]) -> str:
    """The top panel's title: env, dataset, budget and score, then the markers' legend."""
    title = (
        f"{record.get('env', '')} {record.get('dataset', '')}  budget {record.get('budget', '')}"
    )
    if "score" in record:
        title += f"  score {record['score']:.1f}"
    legend = "● estimate  " + ("○ true value  " if bank is not None else "")
    return (
        title.strip()
        + "\n"
        + legend
        + "▲ max-UCB (shaded: band up to it)  dotted: per-step UCB forecasts"
    )


def _plot_schedule(
    ax2: Any, hist: list[dict[str, Any]], names: list[str], colour: dict[str, Any]
) -> None:
    """The bottom panel: one bar per iteration in the row of the candidate fine-tuned."""
    rows = {n: k for k, n in enumerate(names)}
    for h in hist:
        ax2.barh(rows[h["candidate"]], 0.8, left=h["iteration"] - 0.4, color=colour[h["candidate"]])
    ax2.set_yticks(range(len(names)), names, fontsize=8)
    ax2.set_xlabel("online iteration (fine-tune + evaluate)")
    ax2.set_ylabel("fine-tuned")

"""What a finished live run shows: ``summary.md``, its figures, and the terminal table."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def summary_markdown(report: dict[str, Any]) -> str:
    """A human-readable summary of a run's report."""
    c = report["config"]
    lines = [
        f"# o2o run: {report['env']}",
        "",
        f"Dataset `{c['offline']['dataset']}`, {len(report['ope'])} candidates, budget "
        f"{report['budget']:,} online transitions "
        f"({c['online']['finetune_steps']:,} per fine-tuning "
        f"iteration, {c['online']['eval_steps']:,} per evaluation). "
        f"v_B = {report['behavior_value']:.2f}.",
        "",
        "## Selection",
        "",
        "| strategy | selected | checkpoint | estimate | spent | deployments |",
        "|---|---|---|---|---|---|",
    ]
    for s, r in report["strategies"].items():
        est = r["selected"]["estimate"]
        lines.append(
            f"| {s} | {r['selected']['candidate']} | {r['selected']['checkpoint']} | "
            f"{'–' if est is None else f'{est:.2f}'} | "
            f"{r['spent']:,} | {r.get('deployments', '–')} |"
        )
    lines += [
        "",
        f"Deployable policy of `{report['strategy']}`: `policy.d3` (`d3rlpy.load_learnable`).",
        "",
        "## Off-policy estimates",
        "",
        "| rank | candidate | FQE | critic |",
        "|---|---|---|---|",
    ]
    for o in sorted(report["ope"], key=lambda o: o["rank"]):
        lines.append(f"| {o['rank']} | {o['candidate']} | {o['fqe']:.2f} | {o['critic']:.2f} |")
    lines += [
        "",
        f"## History of `{report['strategy']}`",
        "",
        "| # | candidate | checkpoint | estimate | max-UCB | spent |",
        "|---|---|---|---|---|---|",
    ]
    for k, h in enumerate(report["history"], 1):

        def f(x: Any) -> str:
            """A number with two decimals, or a dash for ``None``."""
            return "–" if x is None else f"{x:.2f}"

        lines.append(
            f"| {k} | {h['candidate']} | {h['checkpoint']} | {f(h['estimate'])} | "
            f"{f(h['max_ucb'])} | {h['spent']} |"
        )
    return "\n".join(lines) + "\n"


def write_figures(report: dict[str, Any], fig_dir: Path) -> list[Path]:
    """Timeline figures (estimates per candidate, UCB bands) for strategies with estimates."""
    try:
        from o2o_select.experiments.timeline import plot_ours_timeline
    except ImportError:  # pragma: no cover - plots extra missing
        return []
    out = []
    for s, r in report["strategies"].items():
        hist = [h for h in r["history"] if h.get("estimate") is not None]
        if not hist:
            continue
        for k, h in enumerate(hist, 1):
            h.setdefault("iteration", k)
        rec = {
            "env": report["env"],
            "dataset": report["config"]["offline"]["dataset"],
            "budget": report["budget"],
            "history": hist,
            "selected": r["selected"],
            "behavior_value": report["behavior_value"],
        }
        try:
            out.append(plot_ours_timeline(None, rec, fig_dir / f"{s}-timeline.png"))
        except ImportError:  # pragma: no cover - matplotlib missing
            break
    return out


def print_table(report: dict[str, Any]) -> str:
    """The short table ``o2o run`` prints at the end."""
    rows = [("strategy", "selected", "ckpt", "estimate", "spent")]
    for s, r in report["strategies"].items():
        est = r["selected"]["estimate"]
        rows.append(
            (
                s,
                str(r["selected"]["candidate"]),
                str(r["selected"]["checkpoint"]),
                "-" if est is None else f"{est:.2f}",
                f"{r['spent']}/{r['budget']}",
            )
        )
    w = [max(len(row[k]) for row in rows) for k in range(5)]
    return "\n".join("  ".join(c.ljust(w[k]) for k, c in enumerate(row)) for row in rows)


__all__ = ["print_table", "summary_markdown", "write_figures"]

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
    from o2o_select.rl.ope import confidence_lines

    lines += [
        "",
        f"## How far to trust the OPE ranking (`{report.get('ope_key', 'fqe')}`)",
        "",
        *confidence_lines(report.get("ope_confidence")),
    ]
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
    table = "\n".join("  ".join(c.ljust(w[k]) for k, c in enumerate(row)) for row in rows)
    return table + "\n" + ope_trust_line(report)


def ope_trust_line(report: dict[str, Any]) -> str:
    """One line: whether the run's OPE ranking could be trusted, and why not."""
    conf = report.get("ope_confidence")
    if conf is None:
        return "OPE ranking: no confidence report (see summary.md)"
    if not conf["warnings"]:
        return (
            f"OPE ranking: no warning (top pick {conf['top']} stays on top in "
            f"{conf['p_top_stable']:.0%} of resamples)"
        )
    return f"OPE ranking: NOT trustworthy -- {conf['warnings'][0]} (see summary.md)"


__all__ = ["ope_trust_line", "print_table", "summary_markdown", "write_figures"]

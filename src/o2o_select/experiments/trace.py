"""A replay's steps as text: what a strategy did, what it saw, what was true.

``o2o replay --trace`` prints these so that a claim about *why* a strategy won
or lost on a bank (RESULTS.md's per-bank bullets) comes from a command anyone
can rerun, not from an ad-hoc script.
"""

from __future__ import annotations

from typing import Any

from o2o_select.core import escape
from o2o_select.core.bank.model import CurveBank
from o2o_select.experiments.records import ReplayRecord


def _cell(text: object) -> str:
    """``text`` as one table cell a terminal shows literally: control characters escaped, ``|`` too.

    Names and fallback reasons come from bank files; the full markdown escape
    (``escape.markdown``) would also mark every parenthesis, which a terminal
    shows as is.
    """
    return escape.terminal(text).replace("|", "\\|")


def _num(x: float | None, spec: str = ".1f") -> str:
    """``x`` formatted, or ``-`` where it is missing."""
    return "-" if x is None else format(x, spec)


def _estimate(step: dict[str, Any]) -> str:
    """``mean ± sd (n)`` of a step's observation, ``-`` where it has none."""
    est = step.get("estimate")
    if est is None:
        return "-"
    sd = step.get("sd")
    n = step.get("n_episodes")
    out = f"{est:.1f}"
    if sd is not None:
        out += f" ± {sd:.1f}"
    if n:
        out += f" ({n})"
    return out


def _how(step: dict[str, Any]) -> str:
    """What produced the step's forecast (``ours``) or its phase (tracked strategies)."""
    if "model" in step:
        model = step.get("model") or "-"
        fallback = step.get("fallback")
        return _cell(f"{model} ({fallback})" if fallback else model)
    return _cell(step.get("phase") or step.get("source") or "-")


def format_trace(bank: CurveBank, record: ReplayRecord) -> str:
    """One replay record's steps as a markdown table, with each checkpoint's true value.

    Parameters
    ----------
    bank : CurveBank
        The bank the record was replayed on (its true values fill the
        ``true v`` column; the record's history names candidates by name).
    record : ReplayRecord
        A record with its ``history`` (as :func:`o2o_select.experiments.replay.replay_bank`
        returns it).

    Returns
    -------
    str
        A heading line (bank, strategy, budget, seed, pick and its score), the
        bank's v_B and the ranking's Spearman rho, then one row per step.

    Raises
    ------
    ValueError
        If the record has no history, or names a candidate the bank lacks.
    """
    if record.history is None:
        raise ValueError(
            f"{escape.terminal(record.bank)}: the record of {record.strategy} has no history"
        )
    index = {c.name: i for i, c in enumerate(bank.candidates)}
    pick = record.selected
    head = (
        f"### {_cell(record.bank)} · {_cell(record.strategy)} · N={record.budget} · "
        f"seed {record.seed}: picked {_cell(pick.candidate) if pick else '-'} "
        f"@{pick.checkpoint if pick else '-'} "
        f"(true v {_num(record.value)}, score {record.score:.1f})"
    )
    rho = "-" if record.ranking_rho is None else f"{record.ranking_rho:+.2f}"
    sub = (
        f"v_B {bank.behavior_value:.1f} · random {_num(bank.random_value)} · "
        f"ranked by {_cell(record.ranking or 'ope')} (Spearman rho with v_0 {rho})"
    )
    if not record.history:
        return "\n".join([head, "", sub, "", "(no online steps)"])
    rows = [
        "| # | candidate | ckpt | observed (episodes) | true v | max-UCB "
        "| forecast / phase | spent |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, step in enumerate(record.history):
        name = step["candidate"]
        if name not in index:
            raise ValueError(
                f"{escape.terminal(record.bank)}: the history names {name!r}, not in the bank"
            )
        true_v = bank.true_value(index[name], int(step["checkpoint"]))
        rows.append(
            f"| {step.get('iteration', k + 1)} | {_cell(name)} | {step['checkpoint']} | "
            f"{_estimate(step)} | {true_v:.1f} | {_num(step.get('max_ucb'))} | "
            f"{_how(step)} | {step['spent']} |"
        )
    return "\n".join([head, "", sub, "", *rows])


def format_pool(bank: CurveBank, ranking: str = "ope") -> str:
    """The pool in ranking order: each candidate's score, v_0 and v_J (its last checkpoint).

    Parameters
    ----------
    bank : CurveBank
        A bank whose candidates' ``ope`` already holds the ranking's scores
        (:func:`o2o_select.experiments.replay.rank_by`).
    ranking : str
        The ranking's name, for the heading.

    Returns
    -------
    str
        A markdown table, best-ranked first; ties keep the bank's order.
    """
    order = sorted(range(bank.n_candidates), key=lambda i: -bank.candidates[i].ope)
    last = bank.n_checkpoints - 1
    rows = [
        f"| rank | candidate | {_cell(ranking)} | v_0 | v_J |",
        "|---|---|---|---|---|",
    ]
    for r, i in enumerate(order, start=1):
        c = bank.candidates[i]
        rows.append(
            f"| {r} | {_cell(c.name)} | {c.ope:.1f} | {bank.true_value(i, 0):.1f} | "
            f"{bank.true_value(i, last):.1f} |"
        )
    return "\n".join(rows)

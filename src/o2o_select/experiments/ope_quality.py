"""How well each off-policy estimate a bank carries ranks its candidates (issue 20's target).

A bank records, per candidate, the estimate it ranks by (``ope``) and, since suite v2,
every estimate its OPE stage made (``estimates``: ``fqe``, ``fqe-bounded``, ``critic``,
``fqe-bounded-3k``, ...).  Banks of v1 carry ``fqe`` and ``critic`` as candidate fields
instead.  This module measures each estimate's Spearman rank correlation with the true
pretrained value ``v_0`` (checkpoint 0) and with the value after the last fine-tuning
iteration ``v_J`` (the paper's third open direction: OPE for fine-tuning potential), per
bank and as a mean over banks with a bootstrap interval over banks.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from o2o_select.core.bank import CurveBank
from o2o_select.core.escape import markdown

#: Candidate fields that v1 banks carried before ``estimates`` existed.
LEGACY_FIELDS = ("fqe", "critic")


@dataclass(frozen=True)
class EstimateQuality:
    """One estimate on one bank: its rank correlations with the true values."""

    bank: str
    estimate: str
    rho_v0: float
    rho_final: float
    ranks_bank: bool  # the estimate is the bank's ``ope`` (the one replays rank by)
    regret_v0: float = float("nan")  # normalised regret@1 of its top pick on v_0


def rank_correlation(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Spearman's ρ of ``a`` and ``b`` (:func:`o2o_select.core.ope.spearman`); ``nan`` when
    either is constant or has fewer than two entries (nothing to rank)."""
    from o2o_select.core.ope import spearman

    if len(a) < 2:
        return float("nan")
    return spearman(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def regret_at_k(
    estimate: Sequence[float] | np.ndarray, value: Sequence[float] | np.ndarray, k: int = 1
) -> float:
    """Normalised regret@k of ranking by ``estimate`` (DOPE, Fu et al., ICLR 2021).

    ``(max v − max_{i ∈ top-k(estimate)} v_i) / (max v − min v)``: 0 when the best of the
    ``k`` top-ranked candidates is the best candidate, 1 when it is the worst.  Ties in
    ``estimate`` go to the earlier candidate.  ``nan`` when ``value`` is constant.
    """
    e = np.asarray(estimate, dtype=float)
    v = np.asarray(value, dtype=float)
    span = float(v.max() - v.min()) if v.size else 0.0
    if span == 0.0:
        return float("nan")
    top = np.argsort(-e, kind="stable")[:k]
    return float((v.max() - v[top].max()) / span)


def bank_estimates(bank: CurveBank) -> dict[str, list[float]]:
    """Every estimate that all of ``bank``'s candidates carry, by name, in pool order.

    ``estimates`` entries first; the v1 fields ``fqe`` / ``critic`` where no
    ``estimates`` entry of that name exists.  Non-numeric or non-finite values leave the
    estimate out (it cannot be ranked).
    """
    names: dict[str, list[float]] = {}
    per = []
    for c in bank.candidates:
        est = c.extra.get("estimates")
        row = dict(est) if isinstance(est, Mapping) else {}
        for f in LEGACY_FIELDS:
            if f not in row and f in c.extra:
                row[f] = c.extra[f]
        per.append(row)
    common = set(per[0]) if per else set()
    for row in per[1:]:
        common &= set(row)
    for name in sorted(common):
        vals = [row[name] for row in per]
        ok = all(
            isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in vals
        )
        if ok:
            names[name] = [float(v) for v in vals]
    return names


def ranking_estimate(bank: CurveBank) -> str | None:
    """The name of the estimate ``bank``'s ``ope`` is, from its provenance.

    An attached OPE's ``ope_key`` (``o2o bank attach-ope``), else the config's
    ``[pool] ope_key``; a bank of v1 without one ranks by ``fqe``; ``None`` when the
    bank records no provenance (a bank from another tool).
    """
    prov = bank.extra.get("provenance")
    if not isinstance(prov, Mapping):
        return None
    attached = prov.get("ope_attached")
    if isinstance(attached, Mapping) and isinstance(attached.get("ope_key"), str):
        return str(attached["ope_key"])
    pool = prov.get("config", {}).get("pool", {}) if isinstance(prov.get("config"), Mapping) else {}
    key = pool.get("ope_key", "fqe") if isinstance(pool, Mapping) else "fqe"
    return str(key)


def bank_quality(bank: CurveBank, label: str) -> list[EstimateQuality]:
    """ρ(estimate, v_0) and ρ(estimate, v_J) of every estimate ``bank`` carries.

    ``ranks_bank`` marks the estimate the bank's provenance says its ``ope`` is
    (:func:`ranking_estimate`), not every estimate that happens to equal it.
    """
    v = bank.values()
    ranks_by = ranking_estimate(bank)
    out = []
    for name, vals in bank_estimates(bank).items():
        out.append(
            EstimateQuality(
                bank=label,
                estimate=name,
                rho_v0=rank_correlation(vals, v[:, 0]),
                rho_final=rank_correlation(vals, v[:, -1]),
                ranks_bank=name == ranks_by,
                regret_v0=regret_at_k(vals, v[:, 0]),
            )
        )
    return out


def mean_interval(
    values: Sequence[float], seed: int = 0, reps: int = 2000
) -> tuple[float, float, float]:
    """Mean of ``values`` (banks) and its 95 % percentile-bootstrap interval over banks.

    ``nan`` entries are left out; with fewer than two values the interval is ``nan``.
    The bootstrap is scipy's (``scipy.stats.bootstrap``), seeded.
    """
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if v == v], dtype=float)
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    if x.size < 2 or np.ptp(x) == 0:
        return float(x.mean()), float("nan"), float("nan")
    res = bootstrap(
        (x,),
        np.mean,
        n_resamples=reps,
        confidence_level=0.95,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    ci = res.confidence_interval
    return float(x.mean()), float(ci.low), float(ci.high)


def _fmt(x: float, signed: bool = True) -> str:
    return "–" if x != x else f"{x:+.2f}" if signed else f"{x:.2f}"


def _ci(m: tuple[float, float, float], signed: bool = True) -> str:
    point, lo, hi = m
    if point != point:
        return "–"
    if lo != lo:
        return _fmt(point, signed)
    return f"{_fmt(point, signed)} [{_fmt(lo, signed)}, {_fmt(hi, signed)}]"


def quality_lines(
    rows: Sequence[EstimateQuality], seed: int = 0, chosen_on: Collection[str] = ()
) -> list[str]:
    """The results page's section: ρ per estimate, mean over banks with its interval.

    One summary row per estimate (over the banks that carry it) and one table of ρ(·, v_0)
    per bank and estimate.  ``chosen_on`` names the banks the ranking estimate was chosen
    on (``[replay] ope_chosen_on``): the summary then adds the means over the other banks,
    the held-out figure.  Empty when no bank carries an estimate.
    """
    if not rows:
        return []
    names = sorted({r.estimate for r in rows})
    banks = list(dict.fromkeys(r.bank for r in rows))
    by = {(r.bank, r.estimate): r for r in rows}
    chosen = [b for b in banks if b in chosen_on]
    held = bool(chosen_on)
    lines = [
        "### How well each off-policy estimate ranks",
        "",
        "Spearman ρ between each estimate a bank carries and its candidates' true values: "
        "v_0 (pretrained, checkpoint 0; what the OPE is asked to rank) and v_J (after the "
        "last fine-tuning iteration: fine-tuning potential). Means over the banks that carry "
        "the estimate, with a 95 % percentile-bootstrap interval over banks; *ranks* counts "
        "the banks whose replays rank by it (their `ope`). *Regret@1*: how far the "
        "estimate's top pick falls short of the best pretrained candidate, (max v_0 − v_0 of "
        "the pick) / (max v_0 − min v_0), 0 best and 1 worst (DOPE's normalised regret): "
        "a ranking can correlate well overall and still put a poor candidate on top, and the "
        "top is what OPE and FT spend their budget on.",
        "",
    ]
    if held:
        lines += [
            "The ranking estimate was chosen on "
            + ", ".join(f"`{markdown(c)}`" for c in sorted(chosen_on))
            + f" (`[replay] ope_chosen_on`; {len(chosen)} of these banks). *Held out*: the "
            "means over the other banks, which played no part in the choice.",
            "",
        ]
    head = "| estimate | banks | ranks | mean ρ(·, v_0) | mean ρ(·, v_J) | mean regret@1 |"
    rule = "|---|---|---|---|---|---|"
    if held:
        head += " held-out banks | held out ρ(·, v_0) | held out ρ(·, v_J) | held out regret@1 |"
        rule += "---|---|---|---|"
    lines += [head, rule]
    for n in names:
        rs = [r for r in rows if r.estimate == n]
        row = (
            f"| `{markdown(n)}` | {len(rs)} | {sum(r.ranks_bank for r in rs)} "
            f"| {_ci(mean_interval([r.rho_v0 for r in rs], seed))} "
            f"| {_ci(mean_interval([r.rho_final for r in rs], seed))} "
            f"| {_ci(mean_interval([r.regret_v0 for r in rs], seed), signed=False)} |"
        )
        if held:
            out = [r for r in rs if r.bank not in chosen_on]
            row += (
                f" {len(out)} | {_ci(mean_interval([r.rho_v0 for r in out], seed))} "
                f"| {_ci(mean_interval([r.rho_final for r in out], seed))} "
                f"| {_ci(mean_interval([r.regret_v0 for r in out], seed), signed=False)} |"
            )
        lines.append(row)
    lines += [
        "",
        "ρ(·, v_0) / regret@1 per bank (`*`: the estimate the bank ranks by):",
        "",
        "| bank | " + " | ".join(f"`{markdown(n)}`" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for b in banks:
        cells = []
        for n in names:
            r = by.get((b, n))
            star = "*" if r is not None and r.ranks_bank else ""
            cells.append(
                "" if r is None else f"{_fmt(r.rho_v0)} / {_fmt(r.regret_v0, False)}{star}"
            )
        mark = " (chosen on)" if b in chosen_on else ""
        lines.append(f"| {markdown(b)}{mark} | " + " | ".join(cells) + " |")
    return [*lines, ""]


__all__ = [
    "EstimateQuality",
    "bank_estimates",
    "bank_quality",
    "mean_interval",
    "quality_lines",
    "rank_correlation",
    "ranking_estimate",
    "regret_at_k",
]

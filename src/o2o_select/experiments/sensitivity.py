"""OPE sensitivity: what a strategy scores when the pool is ranked by something else.

A strategy's OPE ranking (the bank's ``ope``) can be replaced, in replay, by a
*ranking* named in text (:func:`parse_ranking`):

``ope``
    the bank's own field (the format's ranking);
``fqe``, ``critic``, ...
    any other numeric per-candidate field a bank carries;
``estimates.NAME``
    the named entry of the candidates' optional ``estimates`` (curve-bank format);
``v0``
    the true pretrained value ``v_0`` (mean return of checkpoint 0), a perfect OPE;
``v0@RHO`` / ``v0@RHO#DRAW``
    ``v_0`` degraded to Spearman rank correlation ``RHO`` with the true values,
    draw ``DRAW`` (default 0) of :func:`degrade`.

How a target ρ is hit (:func:`degrade`).  Gaussian-copula noise: with
``z_i = Φ⁻¹((rank_i − ½) / K)`` the normal scores of the true ranks and
``e_i ~ N(0, 1)``, a proposal ``s = r z + √(1 − r²) e`` has, for a bivariate
normal, Spearman correlation ``(6/π) arcsin(r/2)``, so ``r = 2 sin(π ρ / 6)``
centres the proposals on the target.  With ``K = 16`` candidates one
proposal's sample ρ still scatters by about ±0.2 around it, so proposals are
drawn until the sample ρ is within :data:`RHO_TOLERANCE` of the target (a draw
from the copula model conditioned on the achieved rank correlation); the
achieved ρ is returned and recorded.  Each (bank, ρ, draw) has its own seeded
generator, so a draw is the same for every strategy and every run.

:func:`sensitivity_summary` turns replays at several levels into each
strategy's paper-style overall mean (``tables.table_rows``) per level and
budget, averaged over the draws with their spread; :func:`sensitivity_lines`
and :func:`plot_sensitivity` are the section and figure of ``o2o compare``.
"""

from __future__ import annotations

import math
import re
import zlib
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np

from o2o_select.core.bank import BankError, CurveBank
from o2o_select.core.errors import O2OError
from o2o_select.core.ope import spearman
from o2o_select.experiments.records import ReplayRecord

#: Largest |achieved ρ − target ρ| a degraded ranking may have.
RHO_TOLERANCE = 0.02
#: Proposals tried before :func:`degrade` gives up (never reached for K >= 5 and |ρ| <= 0.95).
MAX_PROPOSALS = 200_000
#: The default ρ levels of ``o2o compare --sensitivity`` (issue 20's grid).
DEFAULT_RHOS = (1.0, 0.8, 0.6, 0.4, 0.2, 0.0, -0.2)

_DEGRADED = re.compile(r"^v0@(?P<rho>[-+]?\d*\.?\d+)(?:#(?P<draw>\d+))?$")
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class Ranking:
    """What ranks the pool in replay (see the module docstring for the text forms).

    ``kind`` is ``"field"`` (a candidate field named ``name``), ``"estimate"``
    (``estimates[name]``), ``"v0"`` (true values) or ``"degraded"`` (``v_0`` at
    target ``rho``, draw ``draw``).
    """

    kind: str
    name: str = ""
    rho: float | None = None
    draw: int = 0

    @property
    def text(self) -> str:
        """The ranking as :func:`parse_ranking` reads it."""
        if self.kind == "field":
            return self.name
        if self.kind == "estimate":
            return f"estimates.{self.name}"
        if self.kind == "v0":
            return "v0"
        return f"v0@{self.rho:g}#{self.draw}"


def parse_ranking(text: str, what: str = "--ope-field") -> Ranking:
    """The :class:`Ranking` named by ``text``.

    Raises
    ------
    O2OError
        One line naming ``what`` for a malformed name or a ρ outside [-1, 1].
    """
    t = text.strip()
    if t == "v0":
        return Ranking("v0")
    if t.startswith("v0@"):
        m = _DEGRADED.match(t)
        if m is None:
            raise O2OError(f"{what} {text!r}: expected v0@RHO or v0@RHO#DRAW, e.g. v0@0.6#2")
        rho = float(m["rho"])
        if not -1.0 <= rho <= 1.0:
            raise O2OError(f"{what} {text!r}: the rank correlation must be in [-1, 1]")
        return Ranking("degraded", rho=rho, draw=int(m["draw"] or 0))
    if t.startswith("estimates."):
        name = t.removeprefix("estimates.")
        if not _NAME.match(name):
            raise O2OError(
                f"{what} {text!r}: an estimate's name is 1-64 letters, digits, '-', '_' or '.'"
            )
        return Ranking("estimate", name)
    if not t or not _NAME.match(t):
        raise O2OError(
            f"{what} {text!r}: expected ope, a candidate field (fqe, critic), "
            "estimates.NAME, v0 or v0@RHO#DRAW"
        )
    return Ranking("field", t)


def degrade(
    values: Sequence[float], rho: float, rng: np.random.Generator, tol: float = RHO_TOLERANCE
) -> tuple[np.ndarray, float]:
    """Scores whose Spearman correlation with ``values`` is ``rho`` within ``tol``.

    Gaussian-copula noise on the normal scores of ``values``' ranks,
    ``s = r z + sqrt(1 - r^2) e`` with ``r = 2 sin(pi rho / 6)``, redrawn until
    the sample rank correlation is within ``tol`` of ``rho`` (module
    docstring).  ``rho = 1`` (``-1``) returns the normal scores (negated).

    Returns
    -------
    tuple
        ``(scores, achieved_rho)``.

    Raises
    ------
    O2OError
        ``rho`` outside [-1, 1], fewer than 3 values, or no proposal within
        ``tol`` after :data:`MAX_PROPOSALS` tries.
    """
    from scipy.stats import rankdata

    v = np.asarray(values, dtype=float)
    if not -1.0 <= rho <= 1.0:
        raise O2OError(f"target rank correlation must be in [-1, 1], got {rho}")
    if v.size < 3:
        raise O2OError(f"degrading a ranking needs at least 3 candidates, got {v.size}")
    nd = NormalDist()
    z = np.array([nd.inv_cdf((r - 0.5) / v.size) for r in rankdata(v)])
    if abs(rho) == 1.0:
        return z * rho, spearman(z * rho, v)
    r = 2.0 * math.sin(math.pi * rho / 6.0)
    for _ in range(MAX_PROPOSALS):
        s = r * z + math.sqrt(1.0 - r * r) * rng.standard_normal(v.size)
        got = spearman(s, v)
        if abs(got - rho) <= tol:
            return s, got
    raise O2OError(
        f"no ranking of {v.size} candidates within {tol} of rank correlation {rho} "
        f"in {MAX_PROPOSALS} draws"
    )


def degrade_seed(bank_name: str, rho: float, draw: int) -> np.random.Generator:
    """The generator of draw ``draw`` at level ``rho`` for the bank file ``bank_name``."""
    return np.random.default_rng(
        [int(draw), zlib.crc32(bank_name.encode()), round(1000 * rho) + 1000, 20]
    )


def true_v0(bank: CurveBank) -> list[float]:
    """The candidates' true pretrained values ``v_0`` (mean return of checkpoint 0)."""
    return [bank.true_value(i, 0) for i in range(len(bank.candidates))]


def ranking_scores(bank: CurveBank, ranking: Ranking, bank_name: str) -> list[float]:
    """Each candidate's score under ``ranking`` (only its order is used).

    Raises
    ------
    BankError
        One line naming the field: a candidate without a finite number there,
        or (``estimates.NAME``) a bank without ``estimates`` or without ``NAME``.
    """
    if ranking.kind == "v0":
        return true_v0(bank)
    if ranking.kind == "degraded":
        rho = 1.0 if ranking.rho is None else ranking.rho
        scores, _ = degrade(true_v0(bank), rho, degrade_seed(bank_name, rho, ranking.draw))
        return [float(x) for x in scores]
    out = []
    for i, c in enumerate(bank.candidates):
        if ranking.kind == "field":
            v = c.ope if ranking.name == "ope" else c.extra.get(ranking.name)
            where = f"field {ranking.name!r}"
        else:
            est = c.extra.get("estimates")
            if not isinstance(est, dict):
                raise BankError(
                    f"{bank.where}: candidate {i} ({c.name}) has no 'estimates' to rank by "
                    f"estimates.{ranking.name}"
                )
            if ranking.name not in est:
                raise BankError(
                    f"{bank.where}: candidate {i} ({c.name}): 'estimates' has no "
                    f"{ranking.name!r} (it has {', '.join(sorted(est)) or 'none'})"
                )
            v = est[ranking.name]
            where = f"field 'estimates.{ranking.name}'"
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise BankError(
                f"{bank.where}: candidate {i} ({c.name}): no finite number in {where} "
                f"to rank by (got {v!r})"
            )
        out.append(float(v))
    return out


def level_fields(
    rhos: Sequence[float],
    draws: int,
    names: tuple[str, str] = ("--sensitivity", "--sensitivity-draws"),
) -> list[str]:
    """Rankings of a sensitivity sweep: ``v0`` for ρ = 1, ``v0@RHO#k`` for ``k < draws`` else.

    ``names`` are what the two settings are called where the user gave them (the options of
    ``o2o compare``, or ``[replay]``'s keys), for the one-line errors.
    """
    if draws < 1:
        raise O2OError(f"{names[1]} must be >= 1, got {draws}")
    out: list[str] = []
    for rho in dict.fromkeys(float(r) for r in rhos):
        if not -1.0 <= rho <= 1.0:
            raise O2OError(f"{names[0]}: rank correlations must be in [-1, 1], got {rho:g}")
        out += ["v0"] if rho == 1.0 else [f"v0@{rho:g}#{k}" for k in range(draws)]
    return out


def estimate_fields(banks: Sequence[CurveBank]) -> list[str]:
    """``estimates.NAME`` for each estimate every candidate of every bank records."""
    names: set[str] | None = None
    for bank in banks:
        for c in bank.candidates:
            est = c.extra.get("estimates")
            have = set(est) if isinstance(est, dict) else set()
            names = have if names is None else names & have
    return [f"estimates.{n}" for n in sorted(names or ())]


def _ranking(rec: ReplayRecord) -> str:
    """The record's ranking (``ope`` for records older than rankings)."""
    return rec.ranking if rec.ranking is not None else "ope"


def _level(rec: ReplayRecord) -> str:
    """The level a record belongs to: its ranking without the draw (``v0@0.6``, ``fqe``)."""
    return _ranking(rec).split("#", 1)[0]


def sensitivity_summary(records: Sequence[ReplayRecord], budgets: Sequence[int]) -> dict[str, Any]:
    """Each strategy's paper-style overall mean per ranking level and budget.

    Records carry :attr:`~ReplayRecord.ranking` (the text of their :class:`Ranking`) and
    :attr:`~ReplayRecord.ranking_rho` (its achieved Spearman ρ with ``v_0`` on their bank).  For
    every level (a ranking without its draw) and budget the overall mean of
    :func:`~o2o_select.experiments.tables.table_rows` is computed per draw;
    the level's ``mean`` averages the draws, ``sd`` is their s.d. (0 for one
    draw) and ``rho`` the achieved ρ averaged over banks and draws.

    Returns
    -------
    dict
        ``{"levels": [{"ranking", "target_rho", "rho", "draws",
        "scores": {budget: {strategy: {"mean", "sd", "per_draw"}}}}]}``,
        levels by decreasing achieved ρ.
    """
    from o2o_select.experiments.tables import table_rows

    by_rank: dict[str, list[ReplayRecord]] = defaultdict(list)
    for r in records:
        by_rank[_ranking(r)].append(r)
    levels: dict[str, dict[str, Any]] = {}
    for text in sorted(by_rank):
        recs = by_rank[text]
        lv = levels.setdefault(
            _level(recs[0]), {"ranking": _level(recs[0]), "draws": [], "rhos": [], "per": {}}
        )
        lv["draws"].append(text)
        per_bank = {r.bank: r.ranking_rho for r in recs}
        lv["rhos"] += [float(x) for x in per_bank.values() if x is not None]
        for b in budgets:
            strategies, rows = table_rows(recs, b)
            overall = rows[-1]["cells"]
            for s in strategies:
                lv["per"].setdefault(b, {}).setdefault(s, []).append(overall[s][0])
    out = []
    for lv in levels.values():
        rk = parse_ranking(lv["ranking"]) if lv["ranking"].startswith("v0") else None
        target = None if rk is None else (1.0 if rk.kind == "v0" else rk.rho)
        scores = {
            str(b): {
                s: {"mean": float(np.mean(v)), "sd": float(np.std(v)), "per_draw": v}
                for s, v in lv["per"].get(b, {}).items()
            }
            for b in budgets
        }
        out.append(
            {
                "ranking": lv["ranking"],
                "target_rho": target,
                "rho": float(np.mean(lv["rhos"])) if lv["rhos"] else None,
                "draws": len(lv["draws"]),
                "scores": scores,
            }
        )
    out.sort(key=lambda d: -(d["rho"] if d["rho"] is not None else -2.0))
    return {"levels": out}


def sensitivity_lines(
    summary: dict[str, Any], budgets: Sequence[int], strategies: Sequence[str]
) -> list[str]:
    """The page's OPE-sensitivity section: a table per budget and the figure."""
    from o2o_select.core import escape
    from o2o_select.experiments.compare.records import md_label as label

    lines = [
        "## OPE sensitivity",
        "",
        "Each strategy replayed with the pool ranked by the banks' true pretrained values "
        "v_0 degraded to a target Spearman rank correlation ρ (Gaussian-copula noise "
        f"conditioned on the achieved ρ, within ±{RHO_TOLERANCE}; seeded draws per level), "
        "next to the ranking of the main tables. Cells: the paper-style overall mean, "
        "averaged over draws ± the s.d. over draws; ρ is the achieved correlation averaged "
        "over banks and draws. It answers how good an OPE must be for a strategy to pay.",
        "",
        "![score versus rank correlation](score_vs_rho.png)",
        "",
    ]
    for b in budgets:
        lines += [
            f"Budget {int(b):,}",
            "",
            "| ranking | ρ(·, v_0) | draws | " + " | ".join(label(s) for s in strategies) + " |",
            "|---|---|---|" + "---|" * len(strategies),
        ]
        for lv in summary["levels"]:
            cells = []
            for s in strategies:
                c = lv["scores"][str(b)].get(s)
                cells.append("–" if c is None else f"{c['mean']:.1f} ± {c['sd']:.1f}")
            rho = "–" if lv["rho"] is None else f"{lv['rho']:+.2f}"
            lines.append(
                f"| {escape.markdown(lv['ranking'])} | {rho} | {lv['draws']} | "
                + " | ".join(cells)
                + " |"
            )
        lines.append("")
    return lines


def plot_sensitivity(
    summary: dict[str, Any], budgets: Sequence[int], strategies: Sequence[str], path: Path
) -> Path:
    """Score versus achieved ρ per strategy (one panel per budget), draws' s.d. as error bars."""
    from o2o_select.core.fsutil import atomic_savefig
    from o2o_select.experiments.compare.figures import _figure, _style
    from o2o_select.experiments.compare.records import is_oracle
    from o2o_select.experiments.compare.records import plot_label as label

    levels = [lv for lv in summary["levels"] if lv["rho"] is not None]
    fig, axes = _figure(4.2 * len(budgets) + 1.8, 4.2, ncols=len(budgets))
    for ax, b in zip(axes, budgets, strict=True):
        for k, s in enumerate(strategies):
            pts = [
                (lv["rho"], lv["scores"][str(b)][s]) for lv in levels if s in lv["scores"][str(b)]
            ]
            if not pts:
                continue
            pts.sort(key=lambda p: p[0])
            x = [p[0] for p in pts]
            st = _style(k, s)
            ax.errorbar(
                x,
                [p[1]["mean"] for p in pts],
                yerr=[p[1]["sd"] for p in pts],
                marker="o",
                markersize=3.5,
                capsize=2,
                linewidth=1.4,
                label=label(s) + (" (oracle)" if is_oracle(s) else ""),
                **st,
            )
        ax.set_title(f"budget {int(b):,}")
        ax.set_xlabel("Spearman ρ(ranking, v_0)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("overall mean normalised score")
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    atomic_savefig(fig, path, dpi=120)
    return path


__all__ = [
    "DEFAULT_RHOS",
    "RHO_TOLERANCE",
    "Ranking",
    "degrade",
    "degrade_seed",
    "estimate_fields",
    "level_fields",
    "parse_ranking",
    "plot_sensitivity",
    "ranking_scores",
    "sensitivity_lines",
    "sensitivity_summary",
    "spearman",
    "true_v0",
]

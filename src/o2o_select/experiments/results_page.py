"""The experiment's report: banks, replay, Tables 1-2, Figure-2 plots and ``results.md``.

Everything here is recomputed from the finished banks (cheap); the replay
records are cached under ``OUT/replay/<key>.json``, keyed by the banks'
sha256 and the ``[replay]`` settings, so a new strategy or budget reruns the
replay only.
"""

from __future__ import annotations

import json
from collections import defaultdict
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.bank import CurveBank, load_bank, normalised_score
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_copy, atomic_write_text
from o2o_select.core.strategies import PAPER_ORDER
from o2o_select.experiments.expconfig import ExperimentConfig
from o2o_select.experiments.measured import (
    COMPUTE_FILE,
    compute_lines,
    load_compute,
    measured_compute,
    merge_compute,
)
from o2o_select.experiments.ope_quality import rank_correlation
from o2o_select.experiments.records import ReplayRecord
from o2o_select.experiments.stages import Pair
from o2o_select.logging import get_logger

#: Short names of the paper's environments.
SHORT = {
    "HopperBulletEnv-v0": "hopper",
    "HalfCheetahBulletEnv-v0": "cheetah",
    "Walker2DBulletEnv-v0": "walker",
    "AntBulletEnv-v0": "ant",
}
#: Relative change of a curve (last 4 checkpoints vs j = 0, in units of v* - random)
#: beyond which a candidate counts as improving or collapsing.
TREND_BAND = 0.05


def kfmt(n: int) -> str:
    """A budget as the paper writes it: ``160K``; small ones in full."""
    return f"{n / 1000:g}K" if n >= 1000 else str(n)


#: Progress lines: INFO records of this module's logger (o2o_select.logging); what a
#: quiet run still shows (a stage rebuilt, a bank left out) is a WARNING record.
_log = get_logger(__name__).info
_warn = get_logger(__name__).warning


def paper_tables() -> dict[str, Any]:
    """The paper's reported Tables 1 and 2 (``paper_tables.json``, transcribed from its source)."""
    text = resources.files("o2o_select.experiments").joinpath("paper_tables.json").read_text()
    return dict(json.loads(text)["tables"])


# -- bank statistics ----------------------------------------------------------------------------


#: A ``medium`` dataset whose v_B lies below this fraction of the way from random to the
#: bank's oracle is flagged on the page: its kind is not what its name says (issue 23).
LOW_MEDIUM_POSITION = 0.2


def dataset_position(behavior_value: float, random_value: float, oracle: float) -> float:
    """``(v_B - random) / (v* - random)``: where the dataset's behaviour lies, 0 random, 1 oracle.

    ``nan`` when no checkpoint of the bank beats the random policy.
    """
    if not float(oracle) > float(random_value):
        return float("nan")
    return normalised_score(behavior_value, random_value, oracle) / 100.0


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.0f} %"


def bank_stats(bank: CurveBank) -> dict[str, Any]:
    """What makes a bank meaningful: v_B vs random, spread of the true curves, oracle vs Best."""
    v = bank.values()
    scale = float(v.max() - bank.random_value) or 1.0
    tail = v[:, -min(4, v.shape[1]) :].mean(axis=1)
    delta = (tail - v[:, 0]) / scale
    ope = np.array([c.ope for c in bank.candidates])
    pick = int(np.argmax(ope))
    made = (bank.extra.get("provenance") or {}).get("dataset") or {}
    return {
        "behavior_value": bank.behavior_value,
        "random_value": bank.random_value,
        "best_v0": float(v[:, 0].max()),
        "oracle": float(v.max()),
        "dataset_position": dataset_position(bank.behavior_value, bank.random_value, v.max()),
        # |D|, as the dataset stage recorded it (a bank made elsewhere may not say)
        "transitions": made.get("transitions"),
        "best_final": float(v[:, -1].max()),
        "ope_pick_v0": float(v[pick, 0]),
        "ope_pick_final": float(v[pick, -1]),
        "improve": int((delta > TREND_BAND).sum()),
        "stagnate": int((np.abs(delta) <= TREND_BAND).sum()),
        "collapse": int((delta < -TREND_BAND).sum()),
        "rank_corr_v0": rank_correlation(ope, v[:, 0]),
        "rank_corr_final": rank_correlation(ope, v[:, -1]),
        "candidates": bank.n_candidates,
        "checkpoints": bank.n_checkpoints,
    }


def _low_medium_lines(stats: dict[str, dict[str, Any]]) -> list[str]:
    """A paragraph naming the ``medium`` banks whose dataset sits near the random policy."""
    low = [
        f"{name} ({_pct(s['dataset_position'])})"
        for name, s in stats.items()
        if s.get("kind") == "medium" and s["dataset_position"] < LOW_MEDIUM_POSITION
    ]
    if not low:
        return []
    return [
        f"Not clearly medium (v_B below {LOW_MEDIUM_POSITION:.0%} of the way from random to "
        f"the oracle): {', '.join(low)}. Where `[dataset] medium_range` is set, the dataset "
        "stage gates the medium snapshot against the behaviour SAC's best before any pool is "
        "trained.",
        "",
    ]


def _f(x: float) -> str:
    return "–" if x != x else f"{x:.1f}"


def _count(n: Any) -> str:
    return f"{n:,}" if isinstance(n, int) and not isinstance(n, bool) else "–"


def stats_table(stats: dict[str, dict[str, Any]]) -> str:
    """Markdown: one row per bank."""
    head = (
        "| bank | transitions | v_B | random | v_B's position | Best v_0 | oracle v* | best v_J "
        "| OPE pick v_0 → v_J | improve / stagnate / collapse | ρ(OPE, v_0) | ρ(OPE, v_J) |\n|"
        + "---|"
        * 12
    )
    rows = [head]
    for name, s in stats.items():
        rows.append(
            f"| {name} | {_count(s.get('transitions'))} | {_f(s['behavior_value'])} "
            f"| {_f(s['random_value'])} "
            f"| {_pct(s['dataset_position'])} | {_f(s['best_v0'])} "
            f"| {_f(s['oracle'])} | {_f(s['best_final'])} | {_f(s['ope_pick_v0'])} → "
            f"{_f(s['ope_pick_final'])} | {s['improve']} / {s['stagnate']} / {s['collapse']} "
            f"| {s['rank_corr_v0']:+.2f} | {s['rank_corr_final']:+.2f} |"
        )
    return "\n".join(rows)


# -- replay ---------------------------------------------------------------------------------------
#: The report's replays, beside its page: kept per bank (file, spec and code unchanged), so a
#: report remade on another machine replays only its new banks.  ``ours``'s replays can
#: differ between machines in a few near-ties (benchmarks/results/replay-drift.md); the
#: kept records are the ones the page was made from.
REPLAY_FILE = "replays.json.gz"
#: The script that builds a committed suite, by its config's name (for the page's remake line).
SUITE_SCRIPTS = {"small": "benchmarks/suite_v2.sh", "small-v1": "benchmarks/suite_small.sh"}


def replay_records(cfg: ExperimentConfig, report: Path, banks: list[Path]) -> list[ReplayRecord]:
    """Replay records of every strategy at every budget (kept in ``report/replays.json.gz``)."""
    from o2o_select.experiments.replay import ReplaySpec, replay_cached

    r = cfg.replay
    spec = ReplaySpec(
        budgets=tuple(r.budgets), seeds=tuple(range(r.seeds)), strategies=tuple(r.strategies)
    )
    _log(
        f"[replay] {len(banks)} banks x {len(r.strategies)} strategies "
        f"x {len(r.budgets)} budgets x {r.seeds} seeds (kept replays reused)"
    )
    got = replay_cached(
        [(spec, [str(b) for b in banks])],
        report / REPLAY_FILE,
        progress=lambda p: _log(f"[replay] {Path(p).name}"),
    )
    return [rec for g in got for rec in g.records]


#: The OPE-sensitivity replays, kept like :data:`REPLAY_FILE` (per bank, spec and code).
SENSITIVITY_FILE = "sensitivity.json.gz"
SENSITIVITY_FIGURE = "score_vs_rho.png"


def sensitivity_section(
    cfg: ExperimentConfig, report: Path, banks: list[Path], main: list[ReplayRecord]
) -> list[str]:
    """The OPE-sensitivity section (``[replay] sensitivity``) and its figure; none when unset.

    Every strategy is replayed with the pool ranked by each level of
    :func:`~o2o_select.experiments.sensitivity.level_fields` and by each estimate all the
    banks carry (``estimates.NAME``), beside ``main`` (the page's own replays).
    """
    import dataclasses

    from o2o_select.experiments.replay import ReplaySpec, replay_cached
    from o2o_select.experiments.sensitivity import (
        estimate_fields,
        level_fields,
        plot_sensitivity,
        sensitivity_lines,
        sensitivity_summary,
    )

    r = cfg.replay
    if not r.sensitivity or not banks:
        return []
    fields = level_fields(r.sensitivity, r.sensitivity_draws)  # not None: checked above
    fields += estimate_fields([load_bank(b) for b in banks])
    base = ReplaySpec(
        budgets=tuple(r.budgets), seeds=tuple(range(r.seeds)), strategies=tuple(r.strategies)
    )
    specs = [dataclasses.replace(base, ope_field=f) for f in fields if f != base.ope_field]
    _log(f"[sensitivity] {len(specs)} rankings x {len(banks)} banks (kept replays reused)")
    got = replay_cached(
        [(sp, [str(b) for b in banks]) for sp in specs],
        report / SENSITIVITY_FILE,
        progress=lambda p: _log(f"[sensitivity] {Path(p).name}"),
    )
    recs = [dataclasses.replace(x, history=None) for g in got for x in g.records]
    summary = sensitivity_summary([*main, *recs], r.budgets)
    plot_sensitivity(summary, r.budgets, r.strategies, report / SENSITIVITY_FIGURE)
    atomic_write_text(report / "sensitivity.json", json.dumps(summary, indent=1) + "\n")
    return sensitivity_lines(summary, r.budgets, r.strategies)


# -- comparison with the paper ---------------------------------------------------------------------
def _cells(records: list[ReplayRecord], budget: int) -> dict[str, dict[str, tuple[float, float]]]:
    from o2o_select.experiments.tables import table_rows

    _, rows = table_rows(records, budget)
    out = {}
    for row in rows:
        if row["kind"] == "cell":
            out[f"{row['env']}:{row['dataset']}"] = row["cells"]
        elif row["kind"] == "env-average":
            out[f"{row['env']}:average"] = row["cells"]
        else:
            out["overall"] = row["cells"]
    return out


def _winner(cells: dict[str, Any]) -> str:
    from o2o_select.core.strategies import STRATEGIES

    ok = {s: m[0] for s, m in cells.items() if not (s in STRATEGIES and STRATEGIES[s].needs_oracle)}
    return max(ok, key=lambda s: ok[s]) if ok else "–"


def paper_budget(budget: int, budgets: tuple[int, ...]) -> str:
    """The paper's budget that plays the role of ``budget``: the same rank among two budgets.

    A scaled config keeps the paper's ratios (8 and 16 iterations of fine-tune +
    evaluate), so its first budget corresponds to 160K and its second to 320K.
    """
    paper = sorted(paper_tables(), key=int)
    ours = sorted(budgets)
    if str(budget) in paper:
        return str(budget)
    if len(ours) == len(paper):
        return paper[ours.index(budget)]
    return ""


def paper_comparison(
    records: list[ReplayRecord], budget: int, budgets: tuple[int, ...] = ()
) -> str:
    """Markdown: ours vs the paper's numbers, for the rows we have.

    Each of our budgets is compared with the paper's budget of the same rank.
    """
    from o2o_select.experiments.tables import LABELS

    ours = _cells(records, budget)
    paper = paper_tables().get(paper_budget(budget, budgets or (budget,)), {})
    cols = PAPER_ORDER  # the paper's Tables 1-2 columns
    head = (
        "| row | "
        + " | ".join(f"{LABELS[c]} (here / paper)" for c in cols)
        + " | winner here / paper |\n|"
        + "---|" * (len(cols) + 2)
    )
    lines = [head]
    for row, cells in ours.items():
        p = paper.get(row)
        parts = []
        for c in cols:
            here = f"{cells[c][0]:.1f}" if c in cells else "–"
            there = f"{p[c][0]:.1f}" if p else "–"
            parts.append(f"{here} / {there}")
        name = (
            row
            if row == "overall"
            else f"{SHORT.get(row.split(':')[0], row.split(':')[0])} {row.split(':')[1]}"
        )
        pw = _winner({c: v for c, v in p.items()}) if p else "–"
        lines.append(
            f"| {name} | " + " | ".join(parts) + f" | {LABELS.get(_winner(cells), '–')} / "
            f"{LABELS.get(pw, '–')} |"
        )
    return "\n".join(lines)


def dataset_build_lines(banks: list[Path]) -> list[str]:
    """Warnings for (env, seed)s whose banks came from different behaviour-SAC runs.

    All kinds of one (env, seed) share one behaviour SAC, and its snapshots' returns are in
    each bank's provenance (``dataset.sac_medium`` / ``sac_expert``).  A dataset stage
    rebuilt on another machine has the same key (the same settings) but not the same SAC:
    torch's CPU kernels differ in the last digits, and training diverges from there.
    """
    from o2o_select.core.bank.jsonio import read_bank_json

    seen: dict[tuple[str, int], dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for b in banks:
        d = read_bank_json(b)
        sac = (d.get("provenance") or {}).get("dataset") or {}
        if sac.get("sac_expert") is None:
            continue  # a random dataset: no SAC in it
        sig = json.dumps([sac.get("sac_medium"), sac.get("sac_expert")], sort_keys=True)
        seen[(str(d["env"]), int(d["seed"]))][sig].append(str(d["dataset"]))
    out = []
    for (env, seed), by in sorted(seen.items()):
        if len(by) > 1:
            groups = "; ".join(
                f"{', '.join(sorted(kinds))}: best snapshot "
                f"{json.loads(sig)[1]['value']:.1f} at step {json.loads(sig)[1]['step']}"
                for sig, kinds in sorted(by.items(), key=lambda kv: sorted(kv[1]))
            )
            out.append(
                f"- **{env} s{seed}**: its banks come from {len(by)} different behaviour-SAC "
                f"runs with the same settings ({groups}): the dataset stage was rebuilt on "
                "another machine, and SAC training is not bit-reproducible across CPUs."
            )
    return out


def _scores_by_seed(
    records: list[ReplayRecord],
) -> tuple[dict[tuple[str, str], list[int]], dict[tuple[str, str, int, str, int], list[float]]]:
    """Pairs with several bank seeds, and every (env, dataset, budget, strategy, seed)'s scores."""
    seeds_of: dict[tuple[str, str], set[int]] = defaultdict(set)
    scores: dict[tuple[str, str, int, str, int], list[float]] = defaultdict(list)
    for r in records:
        if r.bank_seed is None:
            raise O2OError(f"{r.bank}: a replay record without bank_seed (an old record file)")
        sd = int(r.bank_seed)
        seeds_of[(r.env, r.dataset)].add(sd)
        scores[(r.env, r.dataset, int(r.budget), r.strategy, sd)].append(float(r.score))
    multi = {k: sorted(v) for k, v in sorted(seeds_of.items()) if len(v) > 1}
    return multi, scores


def _seed_means(
    scores: dict[tuple[str, str, int, str, int], list[float]], env: str, ds: str, b: int, sd: int
) -> dict[str, float]:
    """Each strategy's mean score over replay seeds on one bank seed's bank at one budget."""
    return {
        c: float(np.mean(v))
        for (e, d, bb, c, s), v in scores.items()
        if (e, d, bb, s) == (env, ds, b, sd)
    }


def seed_table(records: list[ReplayRecord], budgets: tuple[int, ...]) -> str:
    """Markdown: per (env, dataset) built with several seeds, each strategy's score per seed.

    A cell reads ``s0 / s1 ...``: the mean normalised score over replay seeds of each bank
    seed's bank (the paper's cell pools them), then the winner per seed.  Empty when no
    pair has a second seed.
    """
    from o2o_select.experiments.tables import LABELS

    seeds_of, scores = _scores_by_seed(records)
    if not seeds_of:
        return ""
    present = {r.strategy for r in records}
    cols = [c for c in LABELS if c in present]
    head = (
        "| pair | budget | seeds | "
        + " | ".join(LABELS[c] for c in cols)
        + " | winner per seed |\n|"
        + "---|" * (len(cols) + 4)
    )
    lines = [head]
    for (env, ds), seeds in seeds_of.items():
        for b in budgets:
            mean = {sd: _seed_means(scores, env, ds, b, sd) for sd in seeds}
            cells = [
                " / ".join(f"{mean[sd][c]:.1f}" if c in mean[sd] else "–" for sd in seeds)
                for c in cols
            ]
            wins = [
                LABELS.get(_winner({c: (mean[sd][c],) for c in cols if c in mean[sd]}), "–")
                for sd in seeds
            ]
            lines.append(
                f"| {SHORT.get(env, env)} {ds} | {kfmt(b)} | "
                + " / ".join(f"s{sd}" for sd in seeds)
                + " | "
                + " | ".join(cells)
                + f" | {' / '.join(wins)} |"
            )
    return "\n".join(lines)


#: Replications and seed of the page's bootstrap intervals over banks.
OVERALL_REPS, OVERALL_SEED = 2000, 0


def _bank_means(
    records: list[ReplayRecord], budget: int
) -> dict[tuple[str, str], dict[str, dict[str, float]]]:
    """Per (env, dataset) cell, per bank file, each strategy's mean score over replay seeds."""
    acc: dict[tuple[str, str], dict[str, dict[str, list[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for r in records:
        if int(r.budget) == budget:
            acc[(r.env, r.dataset)][r.bank][r.strategy].append(float(r.score))
    return {
        cell: {
            bank: {s: float(np.mean(v)) for s, v in by_s.items()} for bank, by_s in banks.items()
        }
        for cell, banks in acc.items()
    }


def _interval(groups: list[list[float]]) -> str:
    from o2o_select.experiments.stats import nested_bootstrap_mean_ci

    point, lo, hi = nested_bootstrap_mean_ci(groups, OVERALL_REPS, rng=OVERALL_SEED)
    ci = "–" if lo != lo else f"[{lo:.1f}, {hi:.1f}]"
    return f"{point:.1f} {ci}"


def overall_interval_table(records: list[ReplayRecord], budget: int, reference: str = "oe") -> str:
    """Markdown: each strategy's overall score with a 95 % bootstrap interval over banks.

    The overall is the table's *Overall Average*: the mean over (env, dataset) cells of
    each cell's mean, a bank's score being its mean over replay seeds.  The interval
    resamples cells and, within a cell, its banks (the pair's dataset seeds;
    :func:`o2o_select.experiments.stats.nested_bootstrap_mean_ci`), so it says how far
    the overall moves with the pairs and datasets drawn, not with replay noise.  The
    same is done for each bank's difference from ``reference``, with the banks where the
    strategy scores above it.  Empty when ``reference`` was not replayed.
    """
    from o2o_select.experiments.tables import LABELS

    cells = _bank_means(records, budget)
    present = {s for banks in cells.values() for by_s in banks.values() for s in by_s}
    if reference not in present:
        return ""
    ref = LABELS.get(reference, reference)
    lines = [
        f"| strategy | overall [95 % CI] | − {ref} [95 % CI] | banks above {ref} |",
        "|---|---|---|---|",
    ]
    for s in (s for s in LABELS if s in present):
        groups = [[m[s] for m in banks.values() if s in m] for banks in cells.values()]
        groups = [g for g in groups if g]
        diffs = [
            [m[s] - m[reference] for m in banks.values() if s in m and reference in m]
            for banks in cells.values()
        ]
        diffs = [g for g in diffs if g]
        flat = [d for g in diffs for d in g]
        if s == reference or not diffs:
            vs, above = "–", "–"
        else:
            vs, above = _interval(diffs), f"{sum(d > 0 for d in flat)} of {len(flat)}"
        lines.append(f"| {LABELS[s]} | {_interval(groups)} | {vs} | {above} |")
    return "\n".join(lines)


def seed_spread(records: list[ReplayRecord], budgets: tuple[int, ...]) -> str:
    """Markdown: how much a strategy's score moves with the dataset seed, against replay noise.

    Over the pairs built with several seeds, per budget and strategy: the mean score of
    each seed's banks, the mean between-seed range ``max_s m_s - min_s m_s`` of the
    per-seed means ``m_s`` (over replay seeds), and the mean replay-seed standard
    deviation within one bank (``ddof=1``).  A range far above the replay s.d. means one
    dataset per pair, as most of this suite has, decides that pair's cell.  Empty when no
    pair has a second seed.
    """
    from o2o_select.experiments.tables import LABELS

    multi, scores = _scores_by_seed(records)
    if not multi:
        return ""
    present = {r.strategy for r in records}
    n_seeds = max(len(v) for v in multi.values())
    lines = [
        "| budget | strategy | mean per seed (s0 / s1 ...) | mean between-seed range "
        "| mean replay-seed s.d. |",
        "|---|---|---|---|---|",
    ]
    for b in budgets:
        for c in (c for c in LABELS if c in present):
            per_seed: dict[int, list[float]] = defaultdict(list)
            ranges, sds = [], []
            for (env, ds), seeds in multi.items():
                m = {}
                for sd in seeds:
                    v = scores.get((env, ds, b, c, sd))
                    if v:
                        m[sd] = float(np.mean(v))
                        per_seed[sd].append(m[sd])
                        if len(v) > 1:
                            sds.append(float(np.std(v, ddof=1)))
                if len(m) > 1:
                    ranges.append(max(m.values()) - min(m.values()))
            if not ranges:
                continue
            cols = " / ".join(
                f"{np.mean(per_seed[sd]):.1f}" if per_seed.get(sd) else "–"
                for sd in sorted(per_seed)[:n_seeds]
            )
            sd_txt = f"{np.mean(sds):.1f}" if sds else "–"
            lines.append(f"| {kfmt(b)} | {LABELS[c]} | {cols} | {np.mean(ranges):.1f} | {sd_txt} |")
    agree = total = 0
    for (env, ds), seeds in multi.items():
        for b in budgets:
            wins = set()
            for sd in seeds:
                means = _seed_means(scores, env, ds, b, sd)
                wins.add(_winner({c: (m,) for c, m in means.items()}))
            total += 1
            agree += len(wins) == 1
    lines += [
        "",
        f"The winner is the same for every seed in {agree} of {total} (pair, budget) rows.",
    ]
    return "\n".join(lines)


def env_findings(
    records: list[ReplayRecord], stats: dict[str, dict[str, Any]], budgets: tuple[int, ...]
) -> str:
    """Per env: who wins here and in the paper, and the bank facts that explain the difference."""
    from o2o_select.experiments.tables import LABELS

    paper = paper_tables()
    by_env: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for s in stats.values():
        by_env[s["env"]].append(s)
    deploy: dict[tuple[str, int], list[int]] = defaultdict(list)
    for r in records:
        if r.strategy == "ours" and r.deployments is not None:
            deploy[(r.env, r.budget)].append(int(r.deployments))
    out = []
    for env, ss in by_env.items():
        short = SHORT.get(env, env)
        wins = []
        for b in budgets:
            here = _cells(records, b).get(f"{env}:average", {})
            there = paper.get(paper_budget(b, budgets), {}).get(f"{env}:average")
            w = _winner(here)
            txt = (
                f"{kfmt(b)}: {LABELS.get(w, w)} wins here ({here[w][0]:.1f}; Ours "
                f"{here['ours'][0]:.1f}, OE {here['oe'][0]:.1f}, FT {here['ft'][0]:.1f})"
                if w in here and {"ours", "oe", "ft"} <= set(here)
                else f"{kfmt(b)}: –"
            )
            if there:
                txt += (
                    f", {LABELS.get(_winner(there), '–')} in the paper "
                    f"({there[_winner(there)][0]:.1f})"
                )
            d = deploy.get((env, b))
            if d:
                txt += f"; Ours deploys {np.mean(d):.1f} policies on average"
            wins.append(txt)
        imp = sum(s["improve"] for s in ss)
        col = sum(s["collapse"] for s in ss)
        tot = sum(s["candidates"] for s in ss)
        rho = [s["rank_corr_v0"] for s in ss if s["rank_corr_v0"] == s["rank_corr_v0"]]
        gain = [
            (s["ope_pick_final"] - s["ope_pick_v0"]) / ((s["oracle"] - s["random_value"]) or 1.0)
            for s in ss
        ]
        facts = (
            f"{imp} of {tot} candidates improve with fine-tuning, {col} collapse; "
            f"the OPE pick gains {100 * float(np.mean(gain)):+.0f} points of the normaliser "
            f"over J iterations; ρ(OPE, v_0) averages {np.mean(rho):+.2f}"
            if rho
            else ""
        )
        out.append(
            f"- **{short}** ({len(ss)} bank{'s' if len(ss) != 1 else ''}). "
            + "; ".join(wins)
            + ". "
            + facts
            + "."
        )
    return "\n".join(out)


# -- the page --------------------------------------------------------------------------------------
def write_report(cfg: ExperimentConfig, root: Path, pairs: list[Pair], report: Path) -> Path:
    """Copy the finished banks, replay them, write tables, figures and results.md.

    The banks go into ``report/banks``.  A pair not finished in ``root`` whose bank is
    already in ``report/banks``, built with this config's bank settings (its provenance's
    bank key), is reported from that copy: run folders are not kept, the report is.  What
    the banks cost is kept in ``report/compute.json`` for the same reason.
    """
    from o2o_select.experiments.expconfig import bank_key
    from o2o_select.experiments.pipeline import finished_banks

    done = finished_banks(cfg, root, pairs)
    report.mkdir(parents=True, exist_ok=True)
    (report / "banks").mkdir(exist_ok=True)
    (report / "figures").mkdir(exist_ok=True)
    kept = kept_banks(cfg, report, [p for p in pairs if p not in done])
    order = [p for p in pairs if p in done or p in kept]
    banks, stats = _copy_banks({p: done.get(p) or kept[p] for p in order}, report)
    # A kept bank's compute was recorded under the key it was built with.
    keys = {
        p: (bank_key(cfg, p.env, p.kind, p.seed) if p in done else stored_bank_key(kept[p]) or "")
        for p in order
    }
    record = merge_compute(
        load_compute(report / COMPUTE_FILE),
        measured_compute(root, cfg, {p: keys[p] for p in order if p in done}),
    )
    atomic_write_text(report / COMPUTE_FILE, json.dumps(record, indent=1) + "\n")
    lines = _intro_lines(cfg, len(order), len(pairs))
    if kept:
        lines += [
            f"{len(kept)} of these banks are not in this run folder and were reported from "
            "their copies in `banks/` (same bank settings).",
            "",
        ]
    if banks:
        recs = replay_records(cfg, report, banks)
        for b in cfg.replay.budgets:
            md = _write_tables(report, recs, b)
            lines += _budget_lines(cfg, recs, b, md)
        lines += ["## Per environment", "", env_findings(recs, stats, cfg.replay.budgets), ""]
        lines += sensitivity_section(cfg, report, banks, recs)
        seeds = seed_table(recs, tuple(cfg.replay.budgets))
        if seeds:
            lines += [
                "## Seeds",
                "",
                "Pairs built with more than one seed (each seed its own dataset, pool and "
                "sweep): each strategy's mean normalised score over the replay seeds of each "
                "seed's bank. The tables above pool them into one cell, as the paper pools its "
                "four seeds; here is whether the ranking survives a new dataset.",
                "",
                seeds,
                "",
                seed_spread(recs, tuple(cfg.replay.budgets)),
                "",
            ]
    lines += _bank_lines({p.label: stats[p.label] for p in order})
    lines += ope_status_lines(cfg, {p: done.get(p) or kept[p] for p in order})
    lines += estimate_quality_lines(cfg, order, banks)
    mixed = dataset_build_lines(banks)
    if mixed:
        lines += ["### Datasets rebuilt", "", *mixed, ""]
    lines += compute_lines(record, keys, planned=pairs)
    page = report / "results.md"
    atomic_write_text(page, "\n".join(lines))
    _log(f"[report] {page}")
    return page


def kept_banks(cfg: ExperimentConfig, report: Path, pairs: list[Pair]) -> dict[Pair, Path]:
    """The pairs whose bank is already in ``report/banks`` with this config's curves.

    A copy is kept when its provenance proves the same sweep as this config's
    (:func:`~o2o_select.experiments.expconfig.curves_key`): a bank whose OPE was made
    with other settings (v1's, or one attached later) is still the same experiment's
    curves, and :func:`ope_status_lines` says which OPE each bank carries.  A copy
    built with other settings (or unreadable) is left out, and said so.
    """
    from o2o_select.core.bank.jsonio import read_bank_json
    from o2o_select.core.errors import BankError
    from o2o_select.experiments.expconfig import bank_key, curves_key, sweep_key

    out = {}
    for p in pairs:
        f = report / "banks" / f"{p.label}.json.gz"
        if not f.is_file():
            continue
        try:
            doc = read_bank_json(f)
            got = doc.get("provenance", {}).get("stage_keys", {}).get("bank")
            load_bank(f)
        except (BankError, AttributeError) as e:
            _warn(f"[report] {f}: left out, not a readable bank ({e})")
            continue
        same = got == bank_key(cfg, p.env, p.kind, p.seed)
        if not same and curves_key(doc, p.env, p.kind, p.seed) != sweep_key(
            cfg, p.env, p.kind, p.seed
        ):
            _log(f"[report] {f}: left out, built with other bank settings than {cfg.name}")
            continue
        out[p] = f
    return out


def stored_bank_key(path: Path) -> str | None:
    """The bank key a bank file's provenance records (``None`` if it records none)."""
    from o2o_select.core.bank.jsonio import read_bank_json

    got = read_bank_json(path).get("provenance", {}).get("stage_keys", {}).get("bank")
    return got if isinstance(got, str) else None


def ope_status_lines(cfg: ExperimentConfig, banks: dict[Pair, Path]) -> list[str]:
    """Which OPE each reported bank ranks by: this config's, or another (and why).

    A bank carries this config's OPE when its provenance's ``ope`` stage key and
    ranking key match the config's.
    """
    from o2o_select.core.bank.jsonio import read_bank_json
    from o2o_select.experiments.expconfig import ope_stage_key

    rows = [
        "| bank | ranks by | OPE settings | out of range | top pick stable | its pool |",
        "|---|---|---|---|---|---|",
    ]
    current = 0
    for p, f in banks.items():
        doc = read_bank_json(f)
        prov = doc.get("provenance", {})
        keys = prov.get("stage_keys", {})
        pool_cfg = prov.get("config", {}).get("pool", {})
        ope_cfg = prov.get("ope_attached") or {}
        key = ope_cfg.get("ope_key", pool_cfg.get("ope_key", "fqe"))
        steps = ope_cfg.get("ope_steps", pool_cfg.get("ope_steps"))
        mine = keys.get("ope") == ope_stage_key(cfg, p.env, p.kind, p.seed) and (
            key == cfg.pool.ope_key
        )
        current += mine
        kept = prov.get("kept_pool") or (
            "kept" if mine else "not kept (its run folder is gone; the next suite rebuilds it)"
        )
        conf = prov.get("ope_confidence")
        if isinstance(conf, dict):
            n = len(conf.get("candidates", []))
            out_of, stable = f"{conf['n_out_of_range']} of {n}", f"{conf['p_top_stable']:.0%}"
        else:
            out_of, stable = "-", "no report"
        rows.append(
            f"| {p.label} | `{key}` | FQE {steps} steps{' (this config)' if mine else ''} | "
            f"{out_of} | {stable} | {kept} |"
        )
    return [
        "### Which OPE each bank ranks by",
        "",
        f"{current} of {len(banks)} banks rank their candidates by this config's OPE "
        f"(`{cfg.pool.ope_key}`, FQE {cfg.pool.ope_steps} steps); the others keep the "
        "estimate they were built with. *Out of range*: candidates whose FQE estimate lies "
        "outside the values the dataset's rewards allow (the OPE confidence report); *top pick "
        "stable*: how often the top pick stays on top when the initial states are resampled.",
        "",
        *rows,
        "",
    ]


def estimate_quality_lines(
    cfg: ExperimentConfig, order: list[Pair], banks: list[Path]
) -> list[str]:
    """The section on how well each estimate the banks carry ranks (ρ with v_0 and v_J),
    held out from the pairs ``[replay] ope_chosen_on`` names."""
    from o2o_select.experiments.ope_quality import bank_quality, quality_lines

    rows = [
        q for p, f in zip(order, banks, strict=True) for q in bank_quality(load_bank(f), p.label)
    ]
    # The same ENV:KIND:SEED spelling ExperimentConfig validates the names against.
    named = set(cfg.replay.ope_chosen_on or ())
    chosen = {Pair(e, k, s).label for e, k, s in cfg.triples() if f"{e}:{k}:{s}" in named}
    return quality_lines(rows, chosen_on=chosen)


def _copy_banks(
    done: dict[Pair, Path], report: Path
) -> tuple[list[Path], dict[str, dict[str, Any]]]:
    """``(copies, statistics)`` of the banks, copied into ``report/banks`` and drawn.

    A bank already there (a kept copy: ``src`` is its ``report/banks`` file) is not
    rewritten, so its figure is redrawn only when missing.
    """
    from o2o_select.rl.ope import file_sha256

    banks: list[Path] = []
    stats: dict[str, dict[str, Any]] = {}
    for p, src in done.items():
        dst = report / "banks" / f"{p.label}.json.gz"
        fresh = src.resolve() != dst.resolve()
        if fresh and (not dst.is_file() or file_sha256(dst) != file_sha256(src)):
            atomic_copy(src, dst)
        banks.append(dst)
        bank = load_bank(dst)
        stats[p.label] = dict(bank_stats(bank), env=p.env, kind=p.kind)
        fig = report / "figures" / f"{p.label}.png"
        if not fig.is_file() or (fresh and fig.stat().st_mtime < dst.stat().st_mtime):
            from o2o_select.experiments.plots import plot_bank

            plot_bank(bank, fig)
    return banks, stats


def _intro_lines(cfg: ExperimentConfig, n_done: int, n_pairs: int) -> list[str]:
    """The page's title, what was built, how to remake it, and a note on a partial suite."""
    lines = [
        f"# Results: `{cfg.name}`",
        "",
        f"{n_done} of {n_pairs} (env, dataset, seed) banks built "
        f"({cfg.bank.iterations} iterations of {cfg.bank.finetune_steps} fine-tuning transitions, "
        f"{cfg.bank.eval_episodes} evaluation episodes per checkpoint, "
        f"{_n_specs(cfg)} candidates).",
        "Remake: `o2o experiment " + (cfg.source or "CONFIG") + " --out RUN_DIR --report DIR` "
        "(builds what is missing, then this page; `--report-only` reports on what exists)"
        + (
            f". For this suite: `bash {SUITE_SCRIPTS[cfg.name]}`."
            if cfg.name in SUITE_SCRIPTS
            else "."
        ),
        "",
    ]
    if "recommended" in cfg.replay.strategies:
        from o2o_select.core.strategies import RECOMMENDED, RECOMMENDED_CONFIG

        how = "" if RECOMMENDED_CONFIG is None else f" with {RECOMMENDED_CONFIG}"
        lines += [
            f"`Rec.` is `recommended`, today `{RECOMMENDED}`{how} "
            "(`src/o2o_select/core/strategies/recommended.py` says why).",
            "",
        ]
    if n_done < n_pairs:
        lines += [
            "**A partial suite**: average rows cover only the pairs built so far, the paper's "
            "all four datasets of an env; compare cell rows.",
            "",
        ]
    return lines


def _write_tables(report: Path, recs: list[ReplayRecord], b: int) -> str:
    """Write budget ``b``'s table as ``table-<b>.md`` and ``.tex``; return the markdown."""
    from o2o_select.experiments.tables import format_table

    md = format_table(recs, b, "markdown")
    atomic_write_text(report / f"table-{kfmt(b).lower()}.md", md + "\n")
    atomic_write_text(
        report / f"table-{kfmt(b).lower()}.tex", format_table(recs, b, "latex") + "\n"
    )
    return md


def _budget_lines(cfg: ExperimentConfig, recs: list[ReplayRecord], b: int, md: str) -> list[str]:
    """Budget ``b``'s section: its table ``md`` and the comparison with the paper's numbers."""
    return [
        f"## Budget {kfmt(b)} "
        f"({b // (cfg.bank.finetune_steps + cfg.bank.nominal_eval_steps)} "
        f"iterations of fine-tune + evaluate)",
        "",
        f"Normalised scores, mean ± s.d. over {cfg.replay.seeds} replay seeds "
        "and the banks of a row (the paper's protocol).",
        "",
        md,
        "",
        "Beside the paper's numbers at "
        f"{int(paper_budget(b, cfg.replay.budgets) or 0) // 1000}K, "
        "the budget of the same rank (mean only; "
        "the paper's scale is 1M-transition datasets, "
        "200K pretraining steps and 10K + 10K per iteration):",
        "",
        paper_comparison(recs, b, cfg.replay.budgets),
        "",
        *_overall_lines(recs, b),
    ]


def _overall_lines(recs: list[ReplayRecord], b: int) -> list[str]:
    """Budget ``b``'s overall scores with their intervals over banks (none without OE)."""
    table = overall_interval_table(recs, b)
    if not table:
        return []
    return [
        "The overall row with its uncertainty over banks: a 95 % percentile-bootstrap "
        f"interval ({OVERALL_REPS} replications, seed {OVERALL_SEED}) that resamples the "
        "(env, dataset) pairs and, within a pair, its seeds' banks, after averaging the "
        "replay seeds. It measures how far the overall moves with the pairs and datasets "
        "drawn (the ± above is replay noise only). Each bank's difference from OE, the "
        "baseline the paper's Algorithm 1 is claimed to beat, is resampled the same way "
        "(paired).",
        "",
        table,
        "",
    ]


def _bank_lines(stats: dict[str, dict[str, Any]]) -> list[str]:
    """The section on the banks: their statistics table and where the figures are."""
    return [
        "## The banks",
        "",
        "Improve / stagnate / collapse: the mean of the last 4 checkpoints against j = 0, "
        f"beyond ±{TREND_BAND:.0%} of (v* − random). ρ: Spearman rank correlation of the "
        "OPE estimate with the true value. Transitions: the dataset's size |D|. "
        "v_B's position: (v_B − random) / (v* − random), where "
        "the dataset's behaviour lies between the random policy (0 %) and the best checkpoint "
        "of the bank (100 %).",
        "",
        stats_table(stats) if stats else "(none yet)",
        "",
        *_low_medium_lines(stats),
        "Figures (value curves, as in the paper's Figure 2): `figures/`.",
        "",
    ]


def _n_specs(cfg: ExperimentConfig) -> int:
    from o2o_select.experiments.pipeline import _specs

    return len(_specs(cfg))

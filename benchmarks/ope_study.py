"""OPE study: which FQE settings rank the pretrained candidates of a bank, at what cost.

Runs d3rlpy's FQE (:func:`o2o_select.rl.ope.estimate_ope`) on the pretrained pools of
an ``o2o experiment`` folder whose banks are committed, and measures Spearman's rho of
each estimate with the bank's true values: ``v_0`` (the pretrained policy, mean of
checkpoint 0's episodes), ``v_J`` (after the last fine-tuning iteration) and
``v_max`` (the best checkpoint: fine-tuning potential, the paper's third open
direction).  One FQE run per candidate records its estimate at several step counts
(``--snapshots``), so the step-count sweep costs one run.

A rebuilt pool is checked against the bank before it is used: its candidates' greedy
actions on the bank's probe states must match the bank's ``probe_actions`` (else the
pool is not the one the bank was made from, and its rows are marked ``rebuilt: no
match``).

Settings are *chosen* on the ``--select`` pairs only, by a rule fixed in advance
(:func:`choose`): the estimate with the highest mean rho(., v_0) over them, fewer FQE
steps on ties; the other pairs report the chosen estimate's rho.

Usage (the committed study, ``benchmarks/results/ope-study/``, made from pools built with
suite v1's dataset settings; the pools are kept in ``benchmarks/suite-small/kept/``, so the
second command alone reruns it)::

    o2o experiment configs/small-v1.toml --out runs/small --until pretrain \\
        --only HopperBulletEnv-v0:medium:0 --only HopperBulletEnv-v0:random:0 \\
        --keep benchmarks/suite-small/kept
    OMP_NUM_THREADS=1 python benchmarks/ope_study.py --kept benchmarks/suite-small/kept \\
        --config configs/small-v1.toml \\
        --pairs HopperBulletEnv-v0:medium:0 HopperBulletEnv-v0:random:0 \\
        --select HopperBulletEnv-v0:medium:0 --steps 10000 --snapshots 1000,3000 \\
        --out benchmarks/results/ope-study

Resumable: each (pair, candidate) FQE result is cached under ``OUT/raw/``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _pair(label: str) -> Any:
    from o2o_select.experiments.stages import Pair

    env, kind, seed = label.split(":")
    return Pair(env, kind, int(seed))


def _fqe_task(ckpt: str, buffer: str, n_steps: int, seed: int, hidden: list[int],
              snapshots: list[int], out: str) -> dict[str, Any]:  # fmt: skip
    import torch

    from o2o_select.rl.ope import estimate_ope

    torch.set_num_threads(1)
    r = estimate_ope(ckpt, buffer, n_steps, seed, fqe_hidden=tuple(hidden),
                     snapshots=tuple(snapshots), ope_path=out)  # fmt: skip
    return {k: r[k] for k in ("fqe", "fqe_snapshots", "bounds", "critic", "wall_s")}


def _v0_task(ckpt: str, env: str, episodes: int, seed: int, max_steps: int | None) -> float:
    """The pretrained candidate's true value: mean return of ``episodes`` greedy episodes."""
    import torch

    from o2o_select.rl.envs import make_env
    from o2o_select.rl.evaluate import evaluate_episodes
    from o2o_select.rl.pool import load_policy

    torch.set_num_threads(1)
    e = make_env(env, seed, **({} if max_steps is None else {"max_episode_steps": max_steps}))
    try:
        r = evaluate_episodes(load_policy(Path(ckpt)), e, episodes, seed)
    finally:
        e.close()
    return float(np.mean(r.returns))


def estimates_of(r: dict[str, Any], n_steps: int) -> dict[str, float]:
    """Every named estimate one FQE run gives: raw and bounded at each step count, the critic."""
    from o2o_select.core.ope import bounded_score

    lo, hi = r["bounds"]
    steps = {int(k): float(v) for k, v in r["fqe_snapshots"].items()}
    steps[n_steps] = float(r["fqe"])
    out = {"critic": float(r["critic"])}
    for k, v in sorted(steps.items()):
        tag = f"{k // 1000}k" if k % 1000 == 0 else str(k)
        out[f"fqe-{tag}"] = v
        out[f"fqe-bounded-{tag}"] = bounded_score(v, lo, hi)
    return out


def truths(bank: dict[str, Any]) -> dict[str, list[float]]:
    """Per candidate: ``v0``, ``vJ`` (last checkpoint) and ``vmax`` (best checkpoint)."""
    vals = [
        [float(np.mean(c["returns"])) for c in cand["checkpoints"]] for cand in bank["candidates"]
    ]
    return {"v0": [v[0] for v in vals], "vJ": [v[-1] for v in vals], "vmax": [max(v) for v in vals]}


def choose(rows: list[dict[str, Any]], select: set[str]) -> str:
    """The estimate with the highest mean rho(., v_0) over the selection pairs; fewer steps on ties.

    Fixed before any report pair is looked at (module docstring).
    """
    names = sorted({n for r in rows for n in r["rho_v0"]})

    def steps(n: str) -> int:
        tail = n.rsplit("-", 1)[-1]
        return int(tail[:-1]) * 1000 if tail.endswith("k") else (int(tail) if tail.isdigit() else 0)

    means = {
        n: float(np.nanmean([r["rho_v0"][n] for r in rows if r["pair"] in select])) for n in names
    }
    return max(names, key=lambda n: (round(means[n], 6), -steps(n)))


def _mean_ci(xs: list[float]) -> str:
    """``mean [lo, hi]``: a percentile-bootstrap 95 % interval over pools (seeded)."""
    v = np.asarray([x for x in xs if np.isfinite(x)], dtype=float)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return f"{v[0]:+.2f}"
    rng = np.random.default_rng(0)
    boots = rng.choice(v, (2000, v.size)).mean(axis=1)
    return f"{v.mean():+.2f} [{np.percentile(boots, 2.5):+.2f}, {np.percentile(boots, 97.5):+.2f}]"


def render(study: dict[str, Any]) -> str:
    """The study's page: rho per estimate and pool, selection and report pools apart."""
    rows, select = study["rows"], set(study.get("select", []))
    names = sorted({n for r in rows for n in r["rho_v0"]}, key=lambda n: (n.split("-")[0], n))
    sel = [r for r in rows if r["pair"] in select]
    rep = [r for r in rows if r["pair"] not in select]
    out = [
        "# OPE study: which FQE settings rank the candidates",
        "",
        "Made by `benchmarks/ope_study.py` (its docstring has the command). Spearman's rho "
        "between each estimate and the candidates' true value v_0 per pool (16 candidates "
        "each); mean over pools with a 95 % bootstrap interval over pools. Settings are chosen "
        f"on the selection pools ({', '.join(sorted(select))}) by the rule fixed in "
        "`choose()`; the report pools were not used for the choice.",
        "",
        f"**Chosen: `{study.get('chosen')}`.**",
        "",
        "| estimate | " + " | ".join(r["pair"] for r in rows) + " | selection mean | report mean |",
        "|---|" + "---|" * (len(rows) + 2),
    ]
    for n in names:
        cells = [f"{r['rho_v0'].get(n, float('nan')):+.2f}" for r in rows]
        out.append(
            f"| `{n}` | " + " | ".join(cells) + f" | {_mean_ci([r['rho_v0'][n] for r in sel])} | "
            f"{_mean_ci([r['rho_v0'][n] for r in rep])} |"
        )
    out += [
        "",
        "## The pools",
        "",
        "Each pool is kept (dataset and pretrained candidates, sha256-checked) in the "
        "`--kept` folder, so this page reruns from the repository without a rebuild. A "
        "pool counts as a v1 bank's own only when its greedy actions match the bank's "
        "probe actions within 1e-4; otherwise v_0 is measured afresh (16 greedy episodes "
        "per candidate) and v_J / v_max, which need the bank's fine-tuning curves, are not "
        "reported. With one selection pool and one report pool an interval over pools "
        "cannot be formed: the means above are single values, a lead rather than a "
        "suite-wide result.",
        "",
    ]
    out += ["| pool | same pool as the v1 bank | true values from | FQE CPU s per candidate "
            f"(one {study.get('steps', '?')}-step run, shared machine) | value bounds |",
            "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        src = "the bank (8 episodes)" if r.get("same_pool_as_bank") else "fresh greedy episodes"
        lo, hi = r["bounds"]
        out.append(
            f"| {r['pair']} | {'yes' if r.get('same_pool_as_bank') else 'no'} "
            f"(probe diff {r['probe_max_abs_diff']:.3g}) | {src} | "
            f"{r['fqe_cpu_s_per_candidate']:.0f} | [{lo:.4g}, {hi:.4g}] |"
        )
    for t, what in (("vJ", "after the last fine-tuning iteration"), ("vmax", "best checkpoint")):
        have = [r for r in rows if f"rho_{t}" in r]
        if not have:
            continue
        out += ["", f"## rho against v_{t[1:]} ({what}; pools that are the bank's own)", "",
                "| estimate | " + " | ".join(r["pair"] for r in have) + " |",
                "|---|" + "---|" * len(have)]  # fmt: skip
        for n in names:
            out.append(f"| `{n}` | " + " | ".join(f"{r[f'rho_{t}'][n]:+.2f}" for r in have) + " |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--root", type=Path, help="o2o experiment folder holding the pools")
    src.add_argument("--kept", type=Path, help="folder of kept pools (o2o experiment --keep)")
    ap.add_argument("--config", type=Path, required=True, help="its experiment config")
    ap.add_argument("--pairs", nargs="+", required=True, help="ENV:KIND:SEED")
    ap.add_argument("--select", nargs="+", required=True, help="pairs the choice is made on")
    ap.add_argument("--banks", type=Path, default=Path("benchmarks/suite-small/banks"))
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--snapshots", default="1000,3000,10000,20000")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--v0-episodes",
        type=int,
        default=16,
        help="greedy episodes per candidate where the pool is not the bank's (fresh v_0)",
    )
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/ope-study"))
    a = ap.parse_args(argv)

    from o2o_select.core.ope import spearman
    from o2o_select.experiments.attach import PROBE_TOLERANCE, probe_mismatch
    from o2o_select.experiments.expconfig import load_config
    from o2o_select.experiments.keep import load_kept
    from o2o_select.experiments.pipeline import Layout, _specs
    from o2o_select.rl.pool import PRETRAINED
    from o2o_select.rl.scale import ScaleConfig, map_tasks

    cfg = load_config(a.config)
    lay = Layout(a.root, cfg) if a.root is not None else None
    specs = _specs(cfg)
    snaps = [int(x) for x in a.snapshots.split(",") if x]
    rows: list[dict[str, Any]] = []
    a.out.mkdir(parents=True, exist_ok=True)
    for label in a.pairs:
        p = _pair(label)
        bank_path = a.banks / f"{p.env}-{p.kind}-s{p.seed}.json.gz"
        bank = json.loads(gzip.open(bank_path).read())
        names = [c["name"] for c in bank["candidates"]]
        if names != [s.name for s in specs]:
            raise SystemExit(f"{bank_path}: candidates differ from the config's pool")
        if lay is not None:
            # The pool's folder is named by its key, which changed with OPE becoming its own
            # stage (pool/2): take the pair's one pool folder, whatever its key.
            found = sorted((a.root / "offline").glob(f"{p.label}-*/candidates"))
            if len(found) != 1:
                raise SystemExit(f"{a.root}/offline: {len(found)} pool folders for {p.label}")
            ckpts = [found[0] / s.name / PRETRAINED for s in specs]
            buffer = lay.buffer(p)
        else:  # kept pools: verified against their manifests
            kept = load_kept(a.kept / p.label)
            if [c.name for c in kept.candidates] != names:
                raise SystemExit(f"{kept.folder}: candidates differ from the bank's")
            ckpts, buffer = [c.weights for c in kept.candidates], kept.dataset
        t0 = time.perf_counter()
        kws = [
            dict(
                ckpt=str(ckpts[k]),
                buffer=str(buffer),
                n_steps=a.steps,
                seed=p.seed + k,  # the seed the pipeline's OPE stage gives candidate k
                hidden=list(cfg.pool.fqe_hidden),
                snapshots=snaps,
                out=str(a.out / "raw" / p.label / f"{s.name}.json"),
            )
            for k, s in enumerate(specs)
        ]
        scale = ScaleConfig(workers=a.workers)
        mismatch = probe_mismatch(bank, ckpts)
        same_pool = mismatch is not None and mismatch <= PROBE_TOLERANCE
        res = map_tasks(_fqe_task, kws, scale, f"fqe {p.label}", True)
        ests = [estimates_of(r, a.steps) for r in res]
        if same_pool:  # the bank's own pool: its true values, fine-tuned ones included
            tr = truths(bank)
        else:  # another pool from the same recipe: v_0 measured now, no fine-tuning curves
            v0 = map_tasks(_v0_task, [dict(ckpt=str(c), env=p.env, episodes=a.v0_episodes,
                                           seed=10_000 + k,
                                           max_steps=cfg.dataset.max_episode_steps)
                                      for k, c in enumerate(ckpts)],
                           scale, f"v0 {p.label}", True)  # fmt: skip
            tr = {"v0": v0}
        row: dict[str, Any] = {
            "pair": label,
            "bank": str(bank_path),
            "probe_max_abs_diff": mismatch,
            "same_pool_as_bank": same_pool,
            "committed_fqe_vs_rebuilt_3k": [
                [float(c["fqe"]), e.get("fqe-3k")]
                for c, e in zip(bank["candidates"], ests, strict=True)
            ],
            "bounds": res[0]["bounds"],
            "fqe_cpu_s_per_candidate": float(np.mean([r["wall_s"] for r in res])),
            "wall_s": round(time.perf_counter() - t0, 1),
            "candidates": [
                {"name": n, **tr_k, "estimates": e}
                for n, e, tr_k in zip(
                    names,
                    ests,
                    [dict(zip(tr, v, strict=True)) for v in zip(*tr.values(), strict=True)],
                    strict=True,
                )
            ],
        }
        for t in tr:
            row[f"rho_{t}"] = {n: spearman([e[n] for e in ests], tr[t]) for n in ests[0]}
        rows.append(row)
        (a.out / "study.json").write_text(json.dumps({"rows": rows}, indent=1) + "\n")
        print(f"[ope-study] {label}: rho(fqe-3k, v0) {row['rho_v0'].get('fqe-3k'):+.2f}, "
              f"rho(fqe-bounded-30k, v0) {row['rho_v0'].get('fqe-bounded-30k', float('nan')):+.2f}",
              file=sys.stderr, flush=True)  # fmt: skip
    chosen = choose(rows, set(a.select))
    study = {"rows": rows, "select": a.select, "chosen": chosen, "steps": a.steps,
             "snapshots": snaps}  # fmt: skip
    (a.out / "study.json").write_text(json.dumps(study, indent=1) + "\n")
    (a.out / "README.md").write_text(render(study))
    print(f"[ope-study] chosen on {', '.join(a.select)}: {chosen}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

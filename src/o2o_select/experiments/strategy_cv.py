"""Choosing a strategy's settings without tuning on the test: leave-one-environment-out CV.

Every strategy family has a small grid of settings (:data:`GRIDS`).  All
variants are replayed on every bank at every budget.  For each environment
``e``, the setting of a family (and, for the meta-procedure ``auto``, the
family too, or one of the baselines: a user may be best served by plain OE) is
chosen by its mean normalised score on the banks of the *other* environments
and scored on ``e``'s banks; the cross-validated score
of a family is the mean over held-out environments.  Baselines without
settings (OPE, OE, FT, Algorithm 1) are scored as they are.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.core.strategies import (
    AOPSConfig,
    CoverConfig,
    ETCConfig,
    GateConfig,
    HalvingConfig,
    RepairedConfig,
    RUCBEConfig,
)
from o2o_select.experiments.records import ReplayRecord

#: Baselines replayed as they are.
FIXED = ("ope", "oe", "ft", "ours", "ours-explore")


def _grid(name: str, cls: Any, axes: dict[str, Sequence[Any]]) -> dict[str, tuple[str, Any]]:
    out = {}
    keys = list(axes)
    for values in itertools.product(*(axes[k] for k in keys)):
        kw = dict(zip(keys, values, strict=True))
        label = name + "/" + ",".join(f"{k}={v}" for k, v in kw.items())
        out[label] = (name, cls(**kw))
    return out


#: The settings each family may choose from (kept small: every one is replayed on every bank).
GRIDS: dict[str, dict[str, tuple[str, Any]]] = {
    "etc": _grid(
        "etc",
        ETCConfig,
        {
            "shortlist": [0, 4, 8],
            "explore_fraction": [0.125, 0.25, 0.5],
            "check_every": [0, 4],
            "lcb": [0.0, 1.0],
        },
    ),
    "cover": _grid(
        "cover",
        CoverConfig,
        {"shortlist": [0, 8], "min_commit": [1, 4], "check_every": [0, 4], "lcb": [0.0, 1.0]},
    ),
    "halving": _grid(
        "halving",
        HalvingConfig,
        {
            "shortlist": [4, 8, 16],
            "monitor": ["train", "eval"],
            "window": [0.25, 0.5, 1.0],
            "lcb": [0.0, 1.0],
        },
    ),
    "rucbe": _grid(
        "rucbe",
        RUCBEConfig,
        {
            "shortlist": [4, 8, 16],
            "monitor": ["train", "eval"],
            "window": [0.25, 0.5],
            "exploration": [0.1, 1.0],
        },
    ),
    "ours-repaired": _grid(
        "ours-repaired",
        RepairedConfig,
        {
            "pseudo_observations": [1, 5],
            "prior_scale": [0.0, 0.5, 1.0],
            "clip": [None, 0.25, 1.0],
            "monitor": ["eval", "train"],
        },
    ),
    # The dataset-quality gate: OE on datasets with skill in them, FT on random ones.
    "gate": _grid("gate", GateConfig, {"threshold": [0.05, 0.1, 0.25]}),
    # Needs probe actions: used only where every bank records them.
    "aops": _grid(
        "aops",
        AOPSConfig,
        {
            "explore_fraction": [0.125, 0.25, 0.5],
            "beta": [0.5, 2.0],
            "check_every": [0, 4],
            "lcb": [0.0, 1.0],
        },
    ),
}


def variants(families: Sequence[str] | None = None) -> dict[str, tuple[str, Any]]:
    """Every (label -> (strategy, config)) of every family's grid (or of ``families``)."""
    out: dict[str, tuple[str, Any]] = {}
    for f, g in GRIDS.items():
        if families is None or f in families:
            out.update(g)
    return out


def score_table(records: Sequence[ReplayRecord]) -> dict[str, dict[str, float]]:
    """label -> bank -> mean normalised score over seeds and budgets."""
    acc: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        acc[r.strategy][r.bank].append(float(r.score))
    return {s: {b: float(np.mean(v)) for b, v in by.items()} for s, by in acc.items()}


def _mean_over(scores: dict[str, float], banks: Sequence[str]) -> float:
    return float(np.mean([scores[b] for b in banks]))


def leave_one_env_out(
    scores: dict[str, dict[str, float]], bank_env: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """Cross-validated score per family (and ``auto``: the family chosen too), per held-out env.

    Returns ``family -> {"cv": mean over envs, "per_env": {env: score}, "chosen": {env: label}}``.
    Fixed baselines get their plain per-env means under the same averaging.
    """
    envs = sorted(set(bank_env.values()))
    if len(envs) < 2:
        raise O2OError(f"leave-one-env-out needs banks of at least 2 envs, got {envs}")
    banks_of = {e: [b for b, x in bank_env.items() if x == e] for e in envs}
    families: dict[str, list[str]] = {
        f: _covering(list(g), scores, bank_env) for f, g in GRIDS.items()
    }
    families["auto"] = [lab for labs in families.values() for lab in labs] + _covering(
        FIXED, scores, bank_env
    )
    out: dict[str, dict[str, Any]] = {}
    for fam, labels in families.items():
        if not labels:
            continue
        per_env, chosen = {}, {}
        for e in envs:
            train = [b for x in envs if x != e for b in banks_of[x]]
            best = max(labels, key=lambda lab: (_mean_over(scores[lab], train), lab))
            chosen[e] = best
            per_env[e] = _mean_over(scores[best], banks_of[e])
        out[fam] = {
            "cv": float(np.mean(list(per_env.values()))),
            "per_env": per_env,
            "chosen": chosen,
        }
    for s in FIXED:
        if s in scores:
            per_env = {e: _mean_over(scores[s], banks_of[e]) for e in envs}
            out[s] = {
                "cv": float(np.mean(list(per_env.values()))),
                "per_env": per_env,
                "chosen": {},
            }
    return out


def fit_all(scores: dict[str, dict[str, float]], bank_env: dict[str, str], family: str) -> str:
    """The label a family chooses when every bank is training data (env-balanced mean)."""
    envs = sorted(set(bank_env.values()))
    pool = [*variants(), *FIXED] if family == "auto" else list(GRIDS[family])
    labels = _covering(pool, scores, bank_env)

    def balanced(lab: str) -> float:
        """Mean score of label ``lab`` per environment, averaged over the environments."""
        return float(
            np.mean(
                [_mean_over(scores[lab], [b for b, x in bank_env.items() if x == e]) for e in envs]
            )
        )

    return max(labels, key=lambda lab: (balanced(lab), lab))


def config_of(label: str) -> tuple[str, dict[str, Any]]:
    """``(strategy, settings)`` of a variant label (a baseline's settings are ``{}``)."""
    if label in FIXED:
        return label, {}
    name, cfg = variants()[label]
    return name, asdict(cfg)


def _covering(
    labels: Sequence[str], scores: dict[str, dict[str, float]], bank_env: dict[str, str]
) -> list[str]:
    """The labels scored on every bank."""
    return [lab for lab in labels if lab in scores and set(bank_env) <= set(scores[lab])]

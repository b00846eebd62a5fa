"""`ours` stays the paper's Algorithm 1: its replay decisions on the committed Pendulum bank
hash to a pinned digest (strategies added beside it must not move it), with its default
`unfittable = "last"` and with the `legacy` bound it had before (issue 25)."""

import hashlib
import json
from pathlib import Path

from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.experiments.replay import ReplaySpec, replay

BANK = (
    Path(__file__).resolve().parents[2]
    / "benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz"
)
#: sha256 of the canonical decisions (what was fine-tuned or evaluated, in which order, the
#: queue after each step, what was spent and returned), at d4144f4 on an AMD EPYC machine.
#: The same code's selections and scores on this bank equal those its strategy-CV records
#: (benchmarks/results/strategy-cv, made at c0580a3 on another machine) hold.
#: The forecasts' own numbers (`ucb`, `max_ucb`, fallback messages) are left out: arch's
#: maximum-likelihood fits land on different last digits with another CPU's BLAS and SIMD
#: kernels or thread count, so a digest of them pins a machine, not the algorithm.
PINNED = {
    # unfittable = "last" (the default since issue 25), computed where it was introduced on the
    # helper machine; the decisions differ from legacy's from the first unfittable step on.
    ("ours", "last"): "d235cbbae22a5e617cbac5cbd05224637c2d270013db43885f05f996a973aee3",
    ("ours-explore", "last"): "281f5e747048d727488819e4f184b4276eaa76f47e9ad0d3300d67b6fc4e39a5",
    # the bound before issue 25, kept as "legacy": the digests pinned at d4144f4, unchanged
    ("ours", "legacy"): "a6c7a6c3548f54069af35c9fe445eacb49f2a8ba5362599c6939eafa8f71d802",
    ("ours-explore", "legacy"): "331522bf64f677247158727c5a63b544b69ca27fb0e4afdd622cfed2ddfc5a3d",
}
#: ``model`` (which model produced the UCB) depends on whether a fit converged, like ``fallback``.
_FIT_DEPENDENT = ("ucb", "max_ucb", "fallback", "model")


def _round(x):
    # 9 significant digits: immune to last-bit differences, not to any real change.
    if isinstance(x, float):
        return float(f"{x:.9g}")
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_round(v) for v in x]
    return x


def decisions(strategy, unfittable="last"):
    """The canonical decisions of ``strategy``'s replays (2 budgets x 3 seeds)."""
    ours = ForecastSettings(unfittable=unfittable).ours_config()
    spec = ReplaySpec(budgets=(8000, 16000), seeds=(0, 1, 2), strategies=(strategy,), ours=ours)
    recs = replay([str(BANK)], spec)
    keys = ("strategy", "seed", "budget", "selected", "spent", "estimate", "deployments")
    out = []
    for r in json.loads(json.dumps(recs, default=float)):
        d = {k: r[k] for k in keys}
        d["history"] = [
            {k: v for k, v in h.items() if k not in _FIT_DEPENDENT} for h in r["history"]
        ]
        out.append(d)
    return _round(out)


def digest(strategy, unfittable="last"):
    d = decisions(strategy, unfittable)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def test_ours_replay_is_pinned():
    assert ForecastSettings().unfittable == "last"
    for (s, mode), want in PINNED.items():
        assert digest(s, mode) == want, (s, mode)


def test_the_digest_sees_a_changed_decision():
    d = decisions("ours")
    d[0]["history"][0]["candidate"] = "someone else"
    moved = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()
    assert moved != PINNED[("ours", "last")]

"""`ours` stays the paper's Algorithm 1 bit for bit: its replay records on the committed
Pendulum bank hash to a pinned digest (strategies added beside it must not move it)."""

import hashlib
import json
from pathlib import Path

from o2o_select.experiments.replay import ReplaySpec, replay

BANK = (
    Path(__file__).resolve().parents[2]
    / "benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz"
)
#: sha256 of the canonical records, identical at 6382c49 (before any strategy beyond the paper
#: existed) and after they were added, with one BLAS thread (tests/conftest.py): arch's fits,
#: and so the records, differ in later digits with other thread counts.
PINNED = {
    "ours": "0013869f5991090349bad2e83350d29e5ae1e76c679036523053bdedeee6e9dd",
    "ours-explore": "722b47a7ef0e874c179facba148ca955aa312507985d4c3fcdcdd4ae0fadfe69",
}


def _round(x):
    # 9 significant digits: immune to last-bit BLAS differences, not to any real change.
    if isinstance(x, float):
        return float(f"{x:.9g}")
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_round(v) for v in x]
    return x


def digest(strategy: str) -> str:
    recs = replay(
        [str(BANK)], ReplaySpec(budgets=(8000, 16000), seeds=(0, 1, 2), strategies=(strategy,))
    )
    keys = ("strategy", "seed", "budget", "selected", "spent", "estimate", "history")
    canon = _round(json.loads(json.dumps([{k: r[k] for k in keys} for r in recs], default=float)))
    return hashlib.sha256(json.dumps(canon, sort_keys=True).encode()).hexdigest()


def test_ours_replay_is_pinned():
    for s, want in PINNED.items():
        assert digest(s) == want, s

"""`ours` stays the paper's Algorithm 1 bit for bit: its replay records on the committed
Pendulum bank hash to a pinned digest (strategies added beside it must not move it)."""

import hashlib
import json
from pathlib import Path

from o2o_select.experiments.replay import ReplaySpec, replay

BANK = Path(__file__).resolve().parents[2] / "benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz"
#: sha256 of the canonical records, identical at 6382c49 (before any strategy beyond the paper
#: existed) and after they were added.
PINNED = {
    "ours": "9c037c86df8e1d34353ee517ff18c46e4b59f5709f25e8035bea4013f2038d53",
    "ours-explore": "cfe4c17efec512d5404a4febeeac0fe94b44ed4b1392cb7162e3ecdfb4b38612",
}


def digest(strategy: str) -> str:
    recs = replay([str(BANK)], ReplaySpec(budgets=(8000, 16000), seeds=(0, 1, 2), strategies=(strategy,)))
    canon = [{k: r[k] for k in ("strategy", "seed", "budget", "selected", "spent", "estimate", "history")}
             for r in recs]
    return hashlib.sha256(json.dumps(canon, sort_keys=True, default=repr).encode()).hexdigest()


def test_ours_replay_is_pinned():
    for s, want in PINNED.items():
        assert digest(s) == want, s

"""CPU-time estimates of the experiment's tasks, from throughput measured on our machines.

Figures are seconds of one CPU core (one torch thread) with d3rlpy 2.8.1,
measured on a 2-core x86_64 machine (``../shared/notes/costs.md``,
``benchmarks/results/bench_rl.txt``); take them as +-30 %.  Two network
regimes were measured: tiny (hidden units <= 64, batch <= 128) and d3rlpy's
defaults; a config in between is charged the default figures.
"""

from __future__ import annotations

from typing import Any

#: Offline ``fit`` seconds per gradient step: tiny networks / d3rlpy defaults.  CalQL's
#: conservative term samples 10 actions per state, so small networks barely help it
#: (the small suite's [64, 64] bs 64 build measured ~70 ms/step with three processes on
#: two cores, i.e. ~30 ms alone).
FIT_OFFLINE_S = {
    "AWAC": (0.0040, 1 / 37),
    "IQL": (0.0030, 1 / 97),
    "CalQL": (0.030, 1 / 17),
    "ReBRAC": (0.0035, 1 / 46),
}
#: ``fit_online`` seconds per transition (one update each, env step included).
FIT_ONLINE_S = {
    "AWAC": (0.0051, 0.025),
    "IQL": (0.0045, 0.0105),
    "CalQL": (0.0095, 0.057),
    "ReBRAC": (0.0036, 0.022),
}
#: Behaviour SAC seconds per env step (one update each): [64, 64] bs 256 / [256, 256].
SAC_S = (0.020, 0.060)
#: FQE seconds per gradient step: [64, 64] / [256, 256].
FQE_S = (0.004, 0.012)
#: Greedy evaluation, seconds per env step of a bullet env.
EVAL_S = 1 / 2000
#: Rolling a dataset out with a SAC snapshot, seconds per env step.
ROLLOUT_S = 1 / 1200


def _tiny(hidden: Any, batch: Any) -> bool:
    return hidden is not None and max(hidden) <= 64 and (batch is None or batch <= 128)


def fit_seconds(spec: Any, steps: int, mode: str) -> float:
    """CPU seconds of ``steps`` offline (``mode="offline"``) or online updates of a candidate."""
    table = FIT_OFFLINE_S if mode == "offline" else FIT_ONLINE_S
    small, default = table.get(spec.algo, max(table.values()))
    ov = spec.overrides
    return steps * (small if _tiny(ov.get("hidden_units"), ov.get("batch_size")) else default)


def fqe_seconds(pool: Any, steps: int) -> float:
    """CPU seconds of ``steps`` FQE updates."""
    return steps * (FQE_S[0] if max(pool.fqe_hidden) <= 64 else FQE_S[1])


def eval_seconds(env_steps: int) -> float:
    """CPU seconds of ``env_steps`` greedy evaluation steps.

    An upper bound: every episode is taken at full length.
    """
    return env_steps * EVAL_S


def dataset_seconds(d: Any, n_kinds: int, env: str) -> float:
    """CPU seconds of one dataset task.

    The behaviour SAC, its snapshot evaluations and the rollouts.
    """
    sac = d.sac_steps * (SAC_S[0] if max(d.sac_hidden) <= 64 else SAC_S[1])
    return sac + (n_kinds * d.n_transitions + d.snapshots * d.eval_episodes * 1000) * ROLLOUT_S

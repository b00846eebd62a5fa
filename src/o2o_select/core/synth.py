"""Synthetic curve banks with the value-curve shapes of the paper's Figure 2.

Real banks come from live d3rlpy runs (hours of compute); synthetic ones let
strategies, tables and plots be developed and tested in seconds.  Each
candidate follows one of :data:`SHAPES` -- it improves, rises then falls,
stagnates, collapses, or wanders with high variance -- and its recorded
episodes scatter around that curve with heteroscedastic noise and early
terminations.  OPE estimates are correlated with the pretrained value but
noisy and mis-scaled, as FQE's are.  Everything is drawn from one
``numpy.random.Generator`` seeded by ``(seed, env, dataset)``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from o2o_select.core.arena import PAPER_EVAL_STEPS, PAPER_FINETUNE_STEPS
from o2o_select.core.bank import BankCandidate, BankCheckpoint, CurveBank, Episodes
from o2o_select.core.checks import check_positive_int
from o2o_select.core.errors import ConfigError, O2OError

SHAPES = ("improve", "rise-then-fall", "stagnate", "collapse", "high-variance")

SYNTH_ENVS = ("SynthHopper-v0", "SynthHalfCheetah-v0", "SynthWalker2D-v0", "SynthAnt-v0")
SYNTH_DATASETS = ("random", "medium-replay", "medium", "medium-expert")

ALGOS = ("AWAC", "IQL", "CalQL", "ReBRAC")

# The paper's pool: 4 algorithms x {default, half} batch size x {default, half}
# learning rate.  Defaults roughly follow d3rlpy's (batch size, actor lr).
_ALGO_DEFAULTS = {
    "AWAC": (1024, 3e-4),
    "IQL": (256, 3e-4),
    "CalQL": (256, 1e-4),
    "ReBRAC": (1024, 1e-3),
}

# Fine-tuning progress is measured against the paper's largest budget, so a
# shorter or longer bank shows the same curves over its own horizon.
_HORIZON = 320_000


@dataclass(frozen=True)
class _EnvSpec:
    expert: float  # return of a strong policy (normalised score ~1)
    random: float  # return of a uniform-random policy
    terminates: bool  # whether episodes can end early (falls)
    noise: float  # per-episode return noise, in normalised units


@dataclass(frozen=True)
class _DataSpec:
    behavior: float  # v_B in normalised units
    start: float  # mean pretrained value
    start_sd: float
    ceiling: tuple[float, float]  # range of values fine-tuning can reach
    weights: tuple[float, ...]  # probability of each of SHAPES


_ENVS = {
    "SynthHopper-v0": _EnvSpec(2600.0, 20.0, True, 1.2),
    "SynthHalfCheetah-v0": _EnvSpec(3000.0, -280.0, False, 0.6),
    "SynthWalker2D-v0": _EnvSpec(2300.0, 15.0, True, 1.0),
    "SynthAnt-v0": _EnvSpec(3200.0, 380.0, True, 0.9),
}

# Weak data: weak pretrained policies, fine-tuning mostly helps.  Expert data:
# strong pretrained policies, fine-tuning often degrades them.
_DATASETS = {
    "random": _DataSpec(0.03, 0.12, 0.08, (0.55, 0.90), (0.40, 0.15, 0.20, 0.05, 0.20)),
    "medium-replay": _DataSpec(0.25, 0.35, 0.12, (0.70, 1.00), (0.30, 0.20, 0.15, 0.15, 0.20)),
    "medium": _DataSpec(0.42, 0.45, 0.10, (0.65, 0.95), (0.25, 0.25, 0.20, 0.15, 0.15)),
    "medium-expert": _DataSpec(0.70, 0.75, 0.12, (0.80, 1.00), (0.10, 0.25, 0.20, 0.30, 0.15)),
}

# How each family tilts the shape odds (the paper: CalQL tends to improve,
# AWAC to regress after an initial improvement).
_ALGO_TILT = {
    "AWAC": (0.8, 2.0, 1.0, 1.0, 1.0),
    "IQL": (1.0, 1.0, 1.5, 0.8, 1.0),
    "CalQL": (2.0, 0.8, 0.8, 0.5, 1.0),
    "ReBRAC": (1.0, 1.0, 0.8, 1.3, 1.5),
}
_ALGO_START = {"AWAC": -0.03, "IQL": 0.02, "CalQL": 0.0, "ReBRAC": 0.05}


def _stable_hash(s: str) -> int:
    # Python's hash() is salted per process; banks must be reproducible.
    return zlib.crc32(s.encode("utf-8"))


def _env_spec(env: str) -> _EnvSpec:
    if env in _ENVS:
        return _ENVS[env]
    h = _stable_hash(env)
    return _EnvSpec(1500.0 + h % 2500, float(h % 200) - 100.0, True, 1.0)


def _curve(
    shape: str, tau: np.ndarray, s: float, c: float, slow: float, rng: np.random.Generator
) -> np.ndarray:
    """Noise-free value curve in normalised units at progress ``tau`` (0 = pretrained)."""
    if shape == "improve":
        rate = rng.uniform(0.15, 0.5) * slow
        u = s + (c - s) * (1.0 - np.exp(-tau / rate))
        if rng.random() < 0.5:  # the early dip often seen when going online
            x = tau / 0.05
            u = u - rng.uniform(0.0, 0.15) * max(s, 0.05) * x * np.exp(1.0 - x)
        return u
    if shape == "rise-then-fall":
        tp = rng.uniform(0.1, 0.45) * slow
        peak = s + rng.uniform(0.3, 0.8) * (c - s) + 0.05
        final = s * (1.0 - rng.uniform(0.05, 0.4))
        x = np.minimum(tau / tp, 1.0)
        rise = s + (peak - s) * x * (2.0 - x)
        fall = final + (peak - final) * np.exp(-(tau - tp) / rng.uniform(0.1, 0.3))
        return np.where(tau <= tp, rise, fall)
    if shape == "stagnate":
        return s + rng.normal(0.0, 0.05) * tau
    if shape == "collapse":
        tc = rng.uniform(0.1, 0.6) * slow
        pre = s + 0.1 * (c - s) * np.minimum(tau / tc, 1.0)
        floor = rng.uniform(0.0, 0.1)
        after = np.clip(tau - tc, 0.0, None)
        drop = (pre - floor) / (1.0 + np.exp(-(tau - tc) / 0.02))
        recover = rng.uniform(0.0, 0.3) * (s - floor) * (1.0 - np.exp(-after / 0.3))
        return np.asarray(pre - drop + recover * (tau > tc))
    if shape == "high-variance":
        trend = s + rng.uniform(0.0, 0.6) * (c - s) * tau
        # ARCH-like regimes: calm stretches and turbulent ones.
        sigma = np.where(rng.random(tau.shape) < 0.35, 0.15, 0.04)
        e = np.zeros_like(tau)
        for j in range(1, len(tau)):
            e[j] = 0.5 * e[j - 1] + sigma[j] * rng.normal()
        return trend + e
    raise O2OError(f"unknown curve shape {shape!r}; expected one of {SHAPES}")


def _episodes(
    u: float, n: int, spec: _EnvSpec, sd: float, length: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` episodes around normalised value ``u``: returns and lengths."""
    span = spec.expert - spec.random
    per_ep = rng.normal(u, sd, n)
    lengths = np.full(n, length, dtype=np.int64)
    if spec.terminates and length > 1:
        # Weak policies fall more often; a fall ends the episode early.
        p_fail = float(np.clip(0.02 + 0.4 * (1.0 - np.clip(u, 0.0, 1.0)) ** 2, 0.0, 0.6))
        fail = rng.random(n) < p_fail
        lengths[fail] = rng.integers(max(1, length // 20), length, int(fail.sum()))
        per_ep[fail] *= 0.8
    returns = (lengths / length) * (spec.random + per_ep * span)
    return np.round(returns, 2), lengths


#: Most episodes one synthetic bank may draw (evaluation and exploration episodes of
#: every checkpoint): far above the paper's banks (16 x 33 x 100 evaluations), and
#: small enough that the bank is written in well under the 64 MiB a bank file may hold.
MAX_SYNTH_EPISODES = 2_000_000


def synth_episodes(
    n_candidates: int,
    n_checkpoints: int,
    episodes_per_checkpoint: int,
    finetune_steps: int = PAPER_FINETUNE_STEPS,
    episode_length: int = 1000,
    train_episodes: bool = True,
) -> int:
    """How many episodes :func:`synth_bank` draws for these sizes (positive integers).

    Each checkpoint draws ``episodes_per_checkpoint`` evaluations and, from ``j = 1``
    with ``train_episodes``, enough exploration episodes to fill one iteration.
    """
    explore = finetune_steps // max(1, episode_length // 20) + 1 if train_episodes else 0
    return n_candidates * (n_checkpoints * episodes_per_checkpoint + (n_checkpoints - 1) * explore)


def synth_bank(
    env: str = "SynthHopper-v0",
    dataset: str = "medium",
    seed: int = 0,
    n_candidates: int = 16,
    n_checkpoints: int = 33,
    finetune_steps: int = PAPER_FINETUNE_STEPS,
    eval_steps: int = PAPER_EVAL_STEPS,
    episodes_per_checkpoint: int = 100,
    episode_length: int = 1000,
    train_episodes: bool = True,
) -> CurveBank:
    """A reproducible synthetic curve bank.

    Parameters
    ----------
    env, dataset
        Names; the four ``Synth*-v0`` envs and four D4RL-style datasets set
        return scales and difficulty, other names get plausible defaults.
    seed
        Seed; the same ``(seed, env, dataset, sizes)`` always gives the same bank.
    n_candidates, n_checkpoints
        ``K`` and ``J`` (checkpoint 0 is the pretrained policy).
    finetune_steps, eval_steps
        Transitions per fine-tuning iteration and per evaluation.
    episodes_per_checkpoint, episode_length
        Evaluation episodes recorded per checkpoint and their maximum length.
    train_episodes
        Whether checkpoints ``j >= 1`` carry the exploration episodes of the
        iteration that produced them (``train`` blocks).

    Raises
    ------
    O2OError
        If a size is not a positive integer, or the bank would draw more than
        :data:`MAX_SYNTH_EPISODES` episodes (:func:`synth_episodes`).
    """
    sizes = {
        "n_candidates": n_candidates,
        "n_checkpoints": n_checkpoints,
        "finetune_steps": finetune_steps,
        "eval_steps": eval_steps,
        "episodes_per_checkpoint": episodes_per_checkpoint,
        "episode_length": episode_length,
    }
    for key, size in sizes.items():
        check_positive_int(size, f"synth_bank: {key}")
    total = synth_episodes(n_candidates, n_checkpoints, episodes_per_checkpoint,
                           finetune_steps, episode_length, train_episodes)  # fmt: skip
    if total > MAX_SYNTH_EPISODES:
        raise ConfigError(
            f"synth_bank: n_candidates {n_candidates} x n_checkpoints {n_checkpoints} x "
            f"episodes_per_checkpoint {episodes_per_checkpoint} draw {total:,} episodes, "
            f"at most {MAX_SYNTH_EPISODES:,}"
        )
    espec = _env_spec(env)
    plan = _Plan(espec, _DATASETS.get(dataset, _DATASETS["medium"]),
                 np.arange(n_checkpoints) * finetune_steps / _HORIZON, finetune_steps,
                 episodes_per_checkpoint, episode_length, train_episodes)  # fmt: skip
    rng = np.random.default_rng([seed, _stable_hash(env), _stable_hash(dataset)])
    shapes = _shape_slots(n_candidates, rng)
    candidates = [_synth_candidate(i, shapes[i], plan, rng) for i in range(n_candidates)]
    _synth_ope(candidates, espec, rng)
    behavior = espec.random + plan.data.behavior * (espec.expert - espec.random)
    return CurveBank(
        env=env,
        dataset=dataset,
        seed=seed,
        finetune_steps=finetune_steps,
        eval_steps=eval_steps,
        behavior_value=round(float(behavior), 2),
        random_value=espec.random,
        candidates=candidates,
        extra={
            "generator": {
                "name": "o2o_select.core.synth",
                "version": 1,
                "train_episodes": train_episodes,
                **sizes,
            }
        },
    )


@dataclass(frozen=True)
class _Plan:
    """What every candidate of one synthetic bank shares."""

    env: _EnvSpec
    data: _DataSpec
    tau: np.ndarray  # fine-tuning progress of each checkpoint
    finetune_steps: int
    episodes_per_checkpoint: int
    episode_length: int
    train_episodes: bool


def _shape_slots(n_candidates: int, rng: np.random.Generator) -> list[str | None]:
    """Every shape once when ``K`` allows, at random slots.

    ``None`` slots follow the dataset's odds.
    """
    shapes: list[str | None] = [None] * n_candidates
    for k, slot in enumerate(rng.permutation(n_candidates)[: len(SHAPES)]):
        shapes[int(slot)] = SHAPES[k]
    return shapes


def _synth_candidate(
    i: int, shape: str | None, plan: _Plan, rng: np.random.Generator
) -> BankCandidate:
    """Candidate ``i`` of the paper-style grid: its value curve and its checkpoints' episodes."""
    algo = ALGOS[(i // 4) % 4]
    half_bs, half_lr = bool(i % 2), bool((i // 2) % 2)
    bs, lr = _ALGO_DEFAULTS[algo]
    name = f"{algo}-bs{'half' if half_bs else 'default'}-lr{'half' if half_lr else 'default'}"
    if i >= 16:
        name += f"-{i // 16 + 1}"
    dspec = plan.data
    if shape is None:
        w = np.array(dspec.weights) * np.array(_ALGO_TILT[algo])
        shape = SHAPES[int(rng.choice(len(SHAPES), p=w / w.sum()))]
    s = dspec.start + _ALGO_START[algo] + rng.normal(0.0, dspec.start_sd)
    s = float(np.clip(s, 0.01, 1.0))
    c = max(float(rng.uniform(*dspec.ceiling)), s + 0.03)
    slow = 1.4 if half_lr else 1.0  # a smaller learning rate changes the policy slower
    u = _curve(shape, plan.tau, s, c, slow, rng)
    n_checkpoints = len(plan.tau)
    wiggle = np.zeros(n_checkpoints)  # checkpoint-to-checkpoint irregularity
    for j in range(1, n_checkpoints):
        wiggle[j] = 0.6 * wiggle[j - 1] + rng.normal(0.0, 0.015)
    u = np.clip(u + wiggle, -0.05, 1.1)
    u[0] = s
    noise = plan.env.noise * (1.2 if half_bs else 1.0) * (1.8 if shape == "high-variance" else 1.0)
    return BankCandidate(
        name=name,
        algo=algo,
        hparams={
            "batch_size": bs // 2 if half_bs else bs,
            "learning_rate": lr / 2 if half_lr else lr,
        },
        ope=0.0,
        checkpoints=[_synth_checkpoint(u, j, noise, plan, rng) for j in range(n_checkpoints)],
        extra={"shape": shape},
    )


def _synth_checkpoint(u: np.ndarray, j: int, noise: float, plan: _Plan,
                      rng: np.random.Generator) -> BankCheckpoint:  # fmt: skip
    """Checkpoint ``j`` of a curve ``u``: its evaluation and exploration episodes.

    Exploration episodes exist for ``j >= 1`` only.
    """
    espec, length = plan.env, plan.episode_length
    sd = noise * (0.04 + 0.08 * abs(float(u[j])))
    r, ln = _episodes(float(u[j]), plan.episodes_per_checkpoint, espec, sd, length, rng)
    train = None
    if plan.train_episodes and j >= 1:
        # Exploration is noisier and a little worse than evaluation;
        # only episodes completed within the iteration are recorded.
        ut = 0.5 * (u[j - 1] + u[j]) - 0.05 * abs(float(u[j]))
        n_max = plan.finetune_steps // max(1, length // 20) + 1
        tr, tl = _episodes(float(ut), n_max, espec, 1.5 * sd, length, rng)
        keep = np.cumsum(tl) <= plan.finetune_steps
        train = Episodes(tr[keep], tl[keep])
    return BankCheckpoint(Episodes(r, ln), train)


def _synth_ope(candidates: list[BankCandidate], espec: _EnvSpec, rng: np.random.Generator) -> None:
    """Set each candidate's ``ope``: FQE-like, discounted (so mis-scaled), biased and noisy.

    Noisy enough to misorder candidates whose values are close.
    """
    span = espec.expert - espec.random
    v0 = [c.checkpoints[0].value for c in candidates]
    scale = rng.uniform(0.05, 0.3)
    offset = rng.normal(0.0, 0.1) * span
    spread = float(np.std(v0)) + 0.02 * span
    for c_, v in zip(candidates, v0, strict=True):
        est = (v - espec.random) * rng.lognormal(0.0, 0.1) + rng.normal(0.0, 0.6 * spread)
        c_.ope = float(round(scale * (est + offset), 3))

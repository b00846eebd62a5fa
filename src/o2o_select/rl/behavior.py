"""D4RL-style datasets for any gymnasium continuous-control env, from a behaviour SAC.

Recipe (as D4RL did, with d3rlpy's SAC trained online by ``fit_online``):

1. ``random_value``: mean return of ``random_episodes`` full episodes of the
   uniform-random policy (``action_space.sample``).
2. Train SAC for ``sac_steps`` env steps (the first ``random_steps`` with
   uniform actions).  Every ``sac_steps // n_snapshots`` steps, keep a snapshot
   of the weights and its return: the mean over ``eval_episodes`` full episodes
   of the *stochastic* policy (``sample_action``, the one that collects data).
3. ``expert`` = the snapshot with the highest return (earliest on ties).
   ``medium`` = the snapshot whose return is closest to
   ``random_value + MEDIUM_FRACTION * (best - random_value)`` (earliest on
   ties), i.e. 40% of the way from random to best: roughly 1/3-1/2 of the
   best return when the random return is near 0, and still meaningful when
   returns are negative (Pendulum).
4. Datasets of exactly ``n`` transitions (``n`` env steps; the last episode
   is cut and stored as a timeout, see :mod:`o2o_select.rl.datasets`):

   - ``random``: uniform-random actions.
   - ``medium``: the medium snapshot, stochastic actions.
   - ``expert``: the expert (best) snapshot, stochastic actions.
   - ``medium-expert``: ``n // 2`` medium steps then ``n - n // 2`` expert steps.
   - ``medium-replay``: SAC's own experience up to the medium snapshot's step
     ``m``: the last ``n`` steps before it (the content of a FIFO replay buffer
     of capacity ``n`` at that moment); all ``m`` of them, with a
     :class:`DataWarning`, when ``m < n`` (D4RL's medium-replay sizes vary too).

Seeds: ``d3rlpy.seed(seed)``; the SAC training env uses ``seed``, snapshot
evaluation ``seed + 1``, the random-value episodes ``seed + 2``, and the
collection env of kind *k* ``seed + 10 + KINDS.index(k)`` (expert half of
medium-expert: ``+ 100``); each env's reset and action space are seeded.
"""

from __future__ import annotations

import io
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import numpy as np

from o2o_select.core.bank import normalised_score
from o2o_select.core.errors import (
    BehaviorPolicyWarning,
    DatasetQualityError,
    DataWarning,
    O2OError,
)
from o2o_select.logging import get_logger
from o2o_select.rl.datasets import (
    KINDS,
    LoadedDataset,
    action_scaler_for,
    dataset_from_arrays,
    import_d3rlpy,
)
from o2o_select.rl.datasets.config import DatasetConfig, warmup_steps
from o2o_select.rl.envs import make_env, quiet_c_stdout

#: Progress lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info

MEDIUM_FRACTION = 0.4
DATASET_FORMAT = "o2o-dataset/1"


class _Status:
    """One-line progress messages (the ``o2o_select`` logger), at most every ``every`` s."""

    def __init__(self, enabled: bool, every: float = 5.0) -> None:
        self.enabled, self.every = enabled, every
        self._last = -1e9
        self._t0 = time.monotonic()

    def __call__(self, msg: str, force: bool = False) -> None:
        now = time.monotonic()
        if self.enabled and (force or now - self._last >= self.every):
            self._last = now
            _log(f"[o2o dataset {now - self._t0:7.1f}s] {msg}")


@dataclass
class Rollout:
    """Flat arrays of exactly ``n`` env steps (D4RL layout) and which episodes are cut."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    partial: list[int]
    cut_start: list[int]

    @property
    def n_episodes(self) -> int:
        """Number of episode ends (terminal or timeout rows)."""
        return int(np.count_nonzero(self.terminals | self.timeouts))

    def returns(self) -> list[float]:
        """Undiscounted return of each episode."""
        ends = np.flatnonzero(self.terminals | self.timeouts)
        return [float(s.sum()) for s in np.split(self.rewards, ends[:-1] + 1)]


#: The dataset recipe's defaults (``DatasetConfig`` is their one home).
_DC = DatasetConfig()


def _concat(parts: Sequence[Rollout]) -> Rollout:
    offs = np.cumsum([0] + [p.n_episodes for p in parts])
    keys = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in keys}
    return Rollout(
        **cat,
        partial=[int(o + i) for o, p in zip(offs, parts, strict=False) for i in p.partial],
        cut_start=[int(o + i) for o, p in zip(offs, parts, strict=False) for i in p.cut_start],
    )


def rollout(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray],
    n: int,
    seed: int,
    status: _Status,
    label: str = "collect",
) -> Rollout:
    """Run ``policy`` for exactly ``n`` steps; the last episode ends as a timeout.

    A row gets ``terminals`` when the env terminated, ``timeouts`` when it was
    truncated (time limit) or when collection stopped there (then the episode
    is listed in ``partial``).  Terminal wins when both happen.
    """
    obs_dim = env.observation_space.shape
    act_dim = env.action_space.shape
    o = np.empty((n, *obs_dim), np.float32)
    a = np.empty((n, *act_dim), np.float32)
    nx = np.empty((n, *obs_dim), np.float32)
    r = np.empty(n, np.float32)
    term = np.zeros(n, bool)
    tout = np.zeros(n, bool)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    n_done = 0
    partial: list[int] = []
    for t in range(n):
        act = np.asarray(policy(np.asarray(obs, np.float32)), np.float32).reshape(act_dim)
        nobs, rew, te, tr, _ = env.step(act)
        o[t], a[t], r[t], nx[t] = obs, act, float(rew), nobs
        if te:
            term[t] = True
        elif tr or t == n - 1:
            tout[t] = True
            if not tr:
                partial.append(n_done)
        if te or tr:
            n_done += 1
            obs, _ = env.reset()
        else:
            obs = nobs
        status(f"{label}: {t + 1}/{n} steps, {n_done} episodes")
    return Rollout(o, a, r, nx, term, tout, partial, [])


def evaluate(
    env: Any, policy: Callable[[np.ndarray], np.ndarray], n_episodes: int, seed: int
) -> float:
    """Mean undiscounted return of ``n_episodes`` full episodes of ``policy``."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rets: list[float] = []
    ret = 0.0
    while len(rets) < n_episodes:
        obs, rew, te, tr, _ = env.step(policy(np.asarray(obs, np.float32)))
        ret += float(rew)
        if te or tr:
            rets.append(ret)
            ret = 0.0
            obs, _ = env.reset()
    return float(np.mean(rets))


class _Recorder:
    """Wraps the SAC training env and keeps every step it takes (for medium-replay).

    Only one observation array is kept: a step's next observation is the next
    row's observation, except at episode ends, whose final observation is kept
    aside.  ``fit_online`` calls ``reset``/``step`` only, so forwarding the
    spaces and those two methods is enough.
    """

    def __init__(self, env: Any, capacity: int) -> None:
        self.env = env
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.spec = getattr(env, "spec", None)
        self.unwrapped = getattr(env, "unwrapped", env)
        shp = env.observation_space.shape
        self.obs = np.empty((capacity, *shp), np.float32)
        self.act = np.empty((capacity, *env.action_space.shape), np.float32)
        self.rew = np.empty(capacity, np.float32)
        self.term = np.zeros(capacity, bool)
        self.trunc = np.zeros(capacity, bool)
        self.final: dict[int, np.ndarray] = {}
        self.count = 0
        self._cur: np.ndarray | None = None

    def reset(self, **kw: Any) -> Any:
        """Reset the wrapped env and remember its first observation."""
        obs, info = self.env.reset(**kw)
        self._cur = np.asarray(obs, np.float32)
        return obs, info

    def step(self, action: Any) -> Any:
        """Step the wrapped env and record the transition while there is room."""
        nobs, rew, te, tr, info = self.env.step(action)
        t = self.count
        if t < len(self.rew):
            self.obs[t] = self._cur
            self.act[t] = np.asarray(action, np.float32).reshape(self.act.shape[1:])
            self.rew[t], self.term[t], self.trunc[t] = float(rew), bool(te), bool(tr)
            if te or tr:
                self.final[t] = np.asarray(nobs, np.float32)
            self.count += 1
        self._cur = np.asarray(nobs, np.float32)
        return nobs, rew, te, tr, info

    def close(self) -> None:
        """Close the wrapped env."""
        self.env.close()

    def window(self, start: int, stop: int) -> Rollout:
        """Steps ``[start, stop)`` as a rollout; a cut first/last episode is flagged."""
        n = stop - start
        o = self.obs[start:stop].copy()
        nx = np.empty_like(o)
        term = self.term[start:stop].copy()
        tout = self.trunc[start:stop] & ~term
        for j in range(n):
            t = start + j
            if t in self.final:
                nx[j] = self.final[t]
            elif t + 1 < self.count:
                nx[j] = self.obs[t + 1]
            else:
                nx[j] = self._cur  # last recorded step still running
        partial, cut_start = [], []
        if start > 0 and not (self.term[start - 1] or self.trunc[start - 1]):
            partial.append(0)
            cut_start.append(0)
        if not (term[-1] or tout[-1]):
            tout[-1] = True
            last = int(np.count_nonzero(term | tout)) - 1
            if last not in partial:
                partial.append(last)
        return Rollout(o, self.act[start:stop].copy(), self.rew[start:stop].copy(), nx,
                       term, tout, partial, cut_start)  # fmt: skip


@dataclass
class Snapshot:
    """SAC weights (``impl.save_model`` bytes) at one training step, and their return."""

    step: int
    value: float
    weights: bytes


def pick_snapshots(values: Sequence[float], random_value: float) -> tuple[int, int, float]:
    """``(medium index, expert index, medium target)`` by the rule in the module docstring."""
    v = np.asarray(values, dtype=float)
    expert = int(np.argmax(v))
    target = float(random_value + MEDIUM_FRACTION * (v[expert] - random_value))
    medium = int(np.argmin(np.abs(v - target)))
    return medium, expert, target


def medium_position(random_value: float, medium_value: float, expert_value: float) -> float:
    """Where the ``medium`` snapshot lies between the random policy (0) and the SAC's best (1).

    ``(v_medium - v_random) / (v_expert - v_random)`` (D4RL's normalised score
    with the behaviour SAC's best snapshot as the expert); ``nan`` when the
    best did not beat the random policy (the scale has no length).
    """
    if not float(expert_value) > float(random_value):
        return float("nan")
    return normalised_score(medium_value, random_value, expert_value) / 100.0


def check_levels(
    env_id: str,
    seed: int,
    random_value: float,
    medium_value: float,
    expert_value: float,
    medium_range: Sequence[float] | None,
) -> None:
    """Refuse (:class:`DatasetQualityError`) a ``medium`` snapshot outside ``medium_range``.

    A ``medium`` dataset must be clearly between random and expert, or the
    decision problem it poses is not the one its kind names (issue: v1's
    HalfCheetah s1 ``medium`` sat at 15 % of the way to the oracle).
    ``None`` accepts every position.
    """
    if medium_range is None:
        return
    lo, hi = float(medium_range[0]), float(medium_range[1])
    where = f"{env_id} seed {seed}"
    p = medium_position(random_value, medium_value, expert_value)
    if p != p:  # nan: the SAC's best never beat the random policy
        raise DatasetQualityError(
            f"{where}: the behaviour SAC's best snapshot ({expert_value:.4g}) does not beat the "
            f"random policy ({random_value:.4g}), so no medium dataset exists; raise "
            "[dataset] sac_steps"
        )
    if not lo <= p <= hi:
        raise DatasetQualityError(
            f"{where}: the medium snapshot ({medium_value:.4g}) lies at {p:.2f} of the way from "
            f"random ({random_value:.4g}) to the SAC's best ({expert_value:.4g}), outside "
            f"[dataset] medium_range [{lo:g}, {hi:g}]; raise [dataset] snapshots or sac_steps"
        )


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("o2o-select", "d3rlpy", "gymnasium", "torch", "numpy", "h5py",
                "pybullet_envs_gymnasium", "pybullet"):  # fmt: skip
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def make_datasets(
    env_id: str,
    kinds: Sequence[str],
    n_transitions: int,
    seed: int = 0,
    *,
    sac_steps: int = _DC.sac_steps,
    hidden: Sequence[int] = _DC.sac_hidden,
    batch_size: int = _DC.sac_batch_size,
    n_snapshots: int = _DC.snapshots,
    eval_episodes: int = _DC.eval_episodes,
    random_episodes: int = _DC.random_episodes,
    random_steps: int | None = _DC.random_steps,
    max_episode_steps: int | None = _DC.max_episode_steps,
    medium_range: Sequence[float] | None = _DC.medium_range,
    progress: bool = True,
) -> dict[str, LoadedDataset]:
    """Make D4RL-style datasets of several kinds sharing one behaviour-SAC run.

    Parameters
    ----------
    env_id
        Any gymnasium env with a bounded ``Box`` action space and a time limit.
    kinds
        Subset of ``random``, ``medium``, ``medium-replay``, ``medium-expert``, ``expert``.
    n_transitions
        Transitions (= env steps = HDF5 rows) in each dataset.
    seed
        Master seed (derived seeds: module docstring).
    sac_steps
        SAC training env steps (not needed for ``random`` alone).
    hidden, batch_size
        SAC actor and critic hidden sizes and batch size.
    n_snapshots
        Snapshots taken evenly over training (every ``sac_steps // n_snapshots``).
    eval_episodes, random_episodes
        Episodes per snapshot evaluation / for ``random_value``.
    random_steps
        Uniform-random warm-up steps of SAC; by default a tenth of ``sac_steps``, capped
        (:func:`~o2o_select.rl.datasets.config.warmup_steps`).
    max_episode_steps
        Override the env's time limit (``gym.make`` argument).
    medium_range
        Refuse (before any rollout) when the ``medium`` snapshot lies outside
        this ``(lo, hi)`` position (:func:`check_levels`); ``None``: record only.
    progress
        Print one-line status messages to stderr.

    Returns
    -------
    dict
        ``kind -> LoadedDataset`` with provenance (env, kind, seed, SAC settings,
        snapshot steps/returns, medium/expert choice, ``random_value``, versions).
    """
    kinds = list(dict.fromkeys(kinds))
    _check_request(kinds, n_transitions, sac_steps, hidden, batch_size, n_snapshots,
                   eval_episodes, random_episodes)  # fmt: skip
    d3rlpy = import_d3rlpy()
    job = _Job(env_id, kinds, n_transitions, seed, _env_factory(env_id, max_episode_steps),
               _Status(progress))  # fmt: skip
    d3rlpy.seed(seed)
    base = _base_provenance(job, random_episodes, max_episode_steps)
    rollouts: dict[str, Rollout] = {}
    if "random" in kinds:
        rollouts["random"] = _random_rollout(job)
    sac_info: dict[str, Any] = {}
    if any(k != "random" for k in kinds):
        algo, snaps, recorder, sac_info = _train_sac(
            d3rlpy, job.new_env, seed, sac_steps, hidden, batch_size, n_snapshots, eval_episodes,
            random_steps, record="medium-replay" in kinds, status=job.status,
        )  # fmt: skip
        mi, ei = _pick_levels(job, snaps, base["random_value"], sac_info)
        if any(k.startswith("medium") for k in kinds):  # the kinds made from the medium snapshot
            check_levels(env_id, seed, base["random_value"], snaps[mi].value, snaps[ei].value,
                         medium_range)  # fmt: skip
        rollouts.update(_snapshot_rollouts(job, algo, snaps[mi], snaps[ei], recorder, sac_info))
    return {kind: _finish_kind(job, kind, rollouts[kind], base, sac_info) for kind in kinds}


@dataclass
class _Job:
    """What every step of :func:`make_datasets` shares."""

    env_id: str
    kinds: list[str]
    n_transitions: int
    seed: int
    new_env: Callable[[int], Any]
    status: _Status


def _check_request(
    kinds: Sequence[str],
    n_transitions: int,
    sac_steps: int,
    hidden: Sequence[int],
    batch_size: int,
    n_snapshots: int,
    eval_episodes: int,
    random_episodes: int,
) -> None:
    """Refuse arguments of :func:`make_datasets` that cannot make a dataset, before any work."""
    for k in kinds:
        if k not in KINDS:
            raise O2OError(f"unknown dataset kind {k!r}; choose from {', '.join(KINDS)}")
    if not kinds:
        raise O2OError("no dataset kind given")
    if n_transitions < 1:
        raise O2OError(f"n_transitions must be >= 1, got {n_transitions}")
    for name, val in (("eval_episodes", eval_episodes), ("random_episodes", random_episodes),
                      ("n_snapshots", n_snapshots), ("batch_size", batch_size)):  # fmt: skip
        if val < 1:
            raise O2OError(f"{name} must be >= 1, got {val}")
    if not hidden or any(int(h) < 1 for h in hidden):
        raise O2OError(f"hidden sizes must be positive integers, got {list(hidden)}")
    needs_sac = any(k != "random" for k in kinds)
    if needs_sac and sac_steps < n_snapshots:
        raise O2OError(f"sac_steps ({sac_steps}) must be >= n_snapshots ({n_snapshots})")


def _env_factory(env_id: str, max_episode_steps: int | None) -> Callable[[int], Any]:
    """``seed -> env`` of ``env_id`` (time limit overridden if asked); refuses envs without one."""
    env_kw: dict[str, Any] = {}
    if max_episode_steps is not None:
        env_kw["max_episode_steps"] = int(max_episode_steps)

    def new_env(s: int) -> Any:
        """A new env seeded with ``s``; refuses one without a time limit."""
        with quiet_c_stdout():  # pybullet prints on its first (seeded) reset
            env = make_env(env_id, s, **env_kw)
        if getattr(env.spec, "max_episode_steps", None) is None:
            env.close()
            raise O2OError(f"environment {env_id!r} has no time limit; pass max_episode_steps")
        return env

    return new_env


def _base_provenance(
    job: _Job, random_episodes: int, max_episode_steps: int | None
) -> dict[str, Any]:
    """The provenance every kind shares, ``random_value`` (step 1 of the recipe) included."""
    renv = job.new_env(job.seed + 2)
    job.status(
        f"{job.env_id}: evaluating the uniform-random policy ({random_episodes} episodes)", True
    )
    random_value = evaluate(
        renv, lambda _o: renv.action_space.sample(), random_episodes, job.seed + 2
    )
    action_low, action_high = renv.action_space.low.tolist(), renv.action_space.high.tolist()
    renv.close()
    return {
        "format": DATASET_FORMAT,
        "env": job.env_id,
        "seed": job.seed,
        "n_transitions": job.n_transitions,
        "random_value": random_value,
        "random_episodes": random_episodes,
        "max_episode_steps": max_episode_steps,
        "action_low": action_low,
        "action_high": action_high,
        "versions": _versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _random_rollout(job: _Job) -> Rollout:
    """The ``random`` kind: uniform-random actions in the env seeded ``seed + 10``."""
    cenv = job.new_env(job.seed + 10)
    ro = rollout(cenv, lambda _o: cenv.action_space.sample(),
                 job.n_transitions, job.seed + 10, job.status, "random")  # fmt: skip
    cenv.close()
    return ro


def _pick_levels(job: _Job, snaps: Sequence[Snapshot], random_value: float,
                 sac_info: dict[str, Any]) -> tuple[int, int]:  # fmt: skip
    """``(medium, expert)`` snapshot indices (step 3 of the recipe), recorded in ``sac_info``.

    Warns (:class:`BehaviorPolicyWarning`) when no snapshot beat the random policy.
    """
    mi, ei, target = pick_snapshots([s.value for s in snaps], random_value)
    pos = medium_position(random_value, snaps[mi].value, snaps[ei].value)
    sac_info["beat_random"] = bool(snaps[ei].value > random_value)
    if snaps[ei].value <= random_value:
        warnings.warn(
            f"behaviour SAC on {job.env_id} never beat the random policy "
            f"(best {snaps[ei].value:.4g} <= random {random_value:.4g}); "
            "medium/expert data are no better than random; raise sac_steps",
            BehaviorPolicyWarning,
            stacklevel=3,  # the caller of make_datasets
        )
    sac_info.update(
        medium_fraction=MEDIUM_FRACTION,
        medium_target=target,
        medium_position=None if pos != pos else pos,  # strict JSON: no NaN
        medium_snapshot={"index": mi, "step": snaps[mi].step, "value": snaps[mi].value},
        expert_snapshot={"index": ei, "step": snaps[ei].step, "value": snaps[ei].value},
    )
    job.status(
        f"medium = snapshot {mi} (step {snaps[mi].step}, return {snaps[mi].value:.4g}; "
        f"target {target:.4g}), expert = snapshot {ei} (return {snaps[ei].value:.4g})",
        True,
    )
    return mi, ei


def _snapshot_rollouts(job: _Job, algo: Any, medium: Snapshot, expert: Snapshot,
                       recorder: _Recorder | None,
                       sac_info: dict[str, Any]) -> dict[str, Rollout]:  # fmt: skip
    """The SAC kinds' rollouts (step 4 of the recipe), in the order of ``job.kinds``."""

    def policy_of(snap: Snapshot) -> Callable[[np.ndarray], np.ndarray]:
        """Load ``snap``'s weights into the SAC and return its sampling policy."""
        algo.impl.load_model(io.BytesIO(snap.weights))
        return lambda o: algo.sample_action(o[None])[0]

    n, status = job.n_transitions, job.status
    rollouts: dict[str, Rollout] = {}
    for kind in job.kinds:
        ks = job.seed + 10 + KINDS.index(kind)
        if kind in ("medium", "expert"):
            cenv = job.new_env(ks)
            snap = medium if kind == "medium" else expert
            rollouts[kind] = rollout(cenv, policy_of(snap), n, ks, status, kind)
            cenv.close()
        elif kind == "medium-expert":
            n_med = n // 2
            parts = []
            cenv = job.new_env(ks)
            if n_med > 0:
                parts.append(rollout(cenv, policy_of(medium), n_med, ks, status,
                                     "medium-expert (medium half)"))  # fmt: skip
            parts.append(rollout(cenv, policy_of(expert), n - n_med,
                                 ks + 100, status, "medium-expert (expert half)"))  # fmt: skip
            cenv.close()
            rollouts[kind] = _concat(parts)
        elif kind == "medium-replay":
            rollouts[kind] = _replay_rollout(n, medium.step, recorder, sac_info)
    return rollouts


def _replay_rollout(
    n: int, m: int, recorder: _Recorder | None, sac_info: dict[str, Any]
) -> Rollout:
    """``medium-replay``: the last ``n`` SAC steps before the medium snapshot's step ``m``."""
    if m < n:
        # D4RL's medium-replay holds everything SAC saw before the medium
        # level, so its size varies by env; here it is capped at n.
        warnings.warn(
            f"medium-replay: the medium snapshot is at SAC step {m} < "
            f"n_transitions {n}; the dataset has the {m} transitions "
            "SAC collected before it",
            DataWarning,
            stacklevel=4,  # the caller of make_datasets
        )
    if recorder is None:  # pragma: no cover - recorded whenever medium-replay is asked
        raise O2OError("internal: SAC experience was not recorded")
    sac_info["replay_window"] = [max(0, m - n), m]
    return recorder.window(max(0, m - n), m)


def _finish_kind(job: _Job, kind: str, ro: Rollout, base: dict[str, Any],
                 sac_info: dict[str, Any]) -> LoadedDataset:  # fmt: skip
    """The dataset of one kind with its provenance, its transition count checked."""
    env_id, n_transitions = job.env_id, job.n_transitions
    prov = dict(base, kind=kind, dataset=f"{env_id}-{kind}")
    if kind != "random":
        prov["sac"] = sac_info
    prov["episode_count"] = ro.n_episodes
    ds = dataset_from_arrays(
        ro.observations, ro.actions, ro.rewards, ro.terminals, ro.timeouts,
        ro.next_observations, provenance=prov, partial=ro.partial, cut_start=ro.cut_start,
        source=f"{env_id}-{kind}", fmt="generated",
    )  # fmt: skip
    n_got = ds.n_transitions
    n_want = (
        min(n_transitions, sac_info["replay_window"][1])
        if kind == "medium-replay"
        else n_transitions
    )
    if n_got != n_want:  # pragma: no cover - guards the counting invariant
        raise O2OError(f"internal: {kind} has {n_got} transitions, wanted {n_want}")
    ds.provenance["behavior_value"] = ds.behavior_value
    return ds


def _train_sac(
    d3rlpy: Any,
    new_env: Callable[[int], Any],
    seed: int,
    sac_steps: int,
    hidden: Sequence[int],
    batch_size: int,
    n_snapshots: int,
    eval_episodes: int,
    random_steps: int | None,
    record: bool,
    status: _Status,
) -> tuple[Any, list[Snapshot], _Recorder | None, dict[str, Any]]:
    """Train the behaviour SAC online, snapshotting every ``sac_steps // n_snapshots`` steps."""
    from d3rlpy.dataset import create_fifo_replay_buffer
    from d3rlpy.logging import NoopAdapterFactory
    from d3rlpy.models import VectorEncoderFactory

    env = new_env(seed)
    eval_env = new_env(seed + 1)
    rs = warmup_steps(sac_steps, random_steps)
    enc = VectorEncoderFactory([int(h) for h in hidden])
    config = d3rlpy.algos.SACConfig(
        batch_size=batch_size,
        actor_encoder_factory=enc,
        critic_encoder_factory=enc,
        action_scaler=action_scaler_for(env),
    )
    algo = config.create(device="cpu:0")
    every = sac_steps // n_snapshots
    snaps: list[Snapshot] = []
    recorder = _Recorder(env, sac_steps) if record else None
    train_env = recorder if recorder is not None else env
    t0 = time.monotonic()

    def callback(a: Any, _epoch: int, step: int) -> None:
        """Save and evaluate a snapshot every ``sac_steps // n_snapshots`` steps; log progress."""
        if step % every == 0 and len(snaps) < n_snapshots:
            buf = io.BytesIO()
            a.impl.save_model(buf)
            # Same eval seed for every snapshot: common start states make them comparable.
            value = evaluate(eval_env, lambda o: a.sample_action(o[None])[0], eval_episodes,
                             seed + 1)  # fmt: skip
            snaps.append(Snapshot(step, value, buf.getvalue()))
            status(f"sac: step {step}/{sac_steps}, snapshot {len(snaps) - 1} return {value:.4g}",
                   True)  # fmt: skip
        else:
            status(f"sac: step {step}/{sac_steps}")

    algo.fit_online(
        train_env,
        buffer=create_fifo_replay_buffer(limit=max(1, min(sac_steps, 1_000_000)), env=env),
        n_steps=sac_steps,
        n_steps_per_epoch=sac_steps,
        update_interval=1,
        n_updates=1,
        # fit_online samples randomly while total_step < random_steps: +1 gives rs steps.
        random_steps=rs + 1,
        update_start_step=rs,
        logger_adapter=NoopAdapterFactory(),
        show_progress=False,
        callback=callback,
    )
    env.close()
    eval_env.close()
    info = {
        "algo": "SAC",
        "steps": sac_steps,
        "hidden": [int(h) for h in hidden],
        "batch_size": batch_size,
        "random_steps": rs,
        "eval_episodes": eval_episodes,
        "eval_policy": "stochastic (sample_action)",
        "action_scaler": "MinMaxActionScaler" if config.action_scaler is not None else None,
        "snapshot_steps": [s.step for s in snaps],
        "snapshot_returns": [s.value for s in snaps],
        "train_seconds": round(time.monotonic() - t0, 1),
    }
    return algo, snaps, recorder, info

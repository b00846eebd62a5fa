"""Profile one candidate's bank sweep against a plain d3rlpy script doing the same work.

*Ours* is the code a bank sweep runs for one candidate,
:func:`o2o_select.experiments.bankbuild.build_candidate` (a one-candidate
:class:`~o2o_select.rl.live.LiveArena`: ``fit_online``, greedy evaluation episodes,
checkpoint files), timed per stage by wrapping the functions it calls with
``time.perf_counter``:

* ``finetune``: d3rlpy's ``fit_online`` (updates and exploration steps);
* ``evaluate``: :func:`o2o_select.rl.evaluate.evaluate_episodes`;
* ``checkpoint``: ``atomic_save_algo`` (``.d3`` + sha256 sidecar), the online buffer's
  dump (``atomic_output``), its sha256, the ``ft_j.json`` and bank-record JSON writes;
* ``setup``: installing the pretrained file, making the arena and envs, loading the
  learner and its replay buffer;
* ``other``: the rest of ``build_candidate`` (ledger, record reads, closing envs).

*Plain* is a d3rlpy script with no o2o-select code in its timed part: the same learner
(``d3rlpy.load_learnable`` of the same ``pretrained.d3``), ``fit_online`` with the same
``n_steps``, explorer and update settings on the same gymnasium env and time limit,
greedy episodes with ``algo.predict(obs[None])[0]``, and ``algo.save`` once per
iteration.  Both use the same seeds, so their evaluation returns must agree
(``plain_matches_ours``): the check that they did the same work.

The subject is one pretrained candidate of a kept pool
(:func:`o2o_select.experiments.keep.load_kept`, loaded with
:func:`o2o_select.rl.pool.load_policy` as ``attach_kept``'s FQE does); settings default
to the config's ``[bank]`` and ``[dataset] max_episode_steps``.  ``--repeats`` runs
ours and plain in pairs (alternating which goes first) and reports min / median / max.
Also measured: Ray's overhead (one :func:`o2o_select.rl.scale.map_tasks` call of a
trivial task on 2 workers against in-process, cold and warm), and with
``--vector-eval`` greedy evaluation of M episodes sequentially against a
``gymnasium.vector.SyncVectorEnv`` of M copies and against a list of M envs stepping
only the unfinished ones, with ``algo.predict`` batched over the envs (same seeds:
their returns must equal the sequential ones up to float32 rounding, which a batched
forward pass does not share with a one-row pass; the report gives the gap).  A sweep seeds
only the first of a checkpoint's episodes (``evaluate_episodes``); these seed every
episode, as a vector env's ``reset(seed=[...])`` does, so adopting one changes which start
states a bank's episodes get.

``benchmarks/bench_rl.py`` measures throughput (updates/s, env steps/s) per algorithm
on a synthetic dataset; this script measures where one bank sweep's seconds go, on a
kept pool.

Timings only mean something on a quiet machine (nothing else running); the output
records the CPU count, torch threads and load average at the start.  The committed
profiles and what was concluded from them: ``benchmarks/results/profile/README.md``.
Usage (writes ``OUT/profile.json`` and ``OUT/profile.md`` as it goes)::

    OMP_NUM_THREADS=1 python benchmarks/profile_sweep.py \\
        --kept benchmarks/suite-small/kept/HopperBulletEnv-v0-random-s0 \\
        --config configs/small.toml --candidate ReBRAC-bs64-lr1e-3 \\
        --iterations 4 --repeats 3 --vector-eval --cprofile --out benchmarks/results/profile
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import platform
import pstats
import shutil
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("setup", "finetune", "evaluate", "checkpoint", "other")
DEFAULT_CANDIDATE = "ReBRAC-bs64-lr1e-3"  # deterministic: fine-tunes through the explorer


def _say(msg: str) -> None:
    print(f"[profile] {msg}", file=sys.stderr, flush=True)


# -- timing ------------------------------------------------------------------------------------
class StageClock:
    """Seconds and calls per stage; a wrapped call inside another wrapped call is not counted."""

    def __init__(self) -> None:
        self.seconds = {s: 0.0 for s in STAGES}
        self.calls = {s: 0 for s in STAGES}
        self._depth = 0

    @contextlib.contextmanager
    def timing(self, stage: str) -> Iterator[None]:
        """Count the block's wall time to ``stage`` (unless it runs inside another)."""
        outer = self._depth == 0
        self._depth += 1
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._depth -= 1
            if outer:
                self.seconds[stage] += time.perf_counter() - t0
                self.calls[stage] += 1

    def wrap(self, fn: Callable[..., Any], stage: str) -> Callable[..., Any]:
        """``fn`` timed to ``stage``."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            with self.timing(stage):
                return fn(*args, **kwargs)

        return timed

    def wrap_cm(self, fn: Callable[..., Any], stage: str) -> Callable[..., Any]:
        """A context-manager factory ``fn`` whose enter-to-exit time counts to ``stage``."""

        @contextlib.contextmanager
        def timed(*args: Any, **kwargs: Any) -> Iterator[Any]:
            with self.timing(stage), fn(*args, **kwargs) as value:
                yield value

        return timed


@contextlib.contextmanager
def patched(targets: list[tuple[Any, str, Callable[[Any], Any]]]) -> Iterator[None]:
    """Replace ``obj.attr`` by ``make(original)`` for each target while the block runs."""
    saved = [(obj, attr, obj.__dict__[attr]) for obj, attr, _ in targets]
    try:
        for obj, attr, make in targets:
            setattr(obj, attr, make(getattr(obj, attr)))
        yield
    finally:
        for obj, attr, old in reversed(saved):
            setattr(obj, attr, old)


def _rel(p: Path) -> str:
    """``p`` relative to the repository when inside it (the form the command is written in)."""
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def _summary(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


# -- the subject ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Subject:
    """One kept candidate and the sweep settings it is profiled with."""

    name: str
    spec: dict[str, Any]
    env_id: str
    seed: int
    dataset: Path
    pretrained_dir: Path  # <dir>/<name>/pretrained.d3 (+ sha256 sidecar)
    iterations: int
    eval_episodes: int
    finetune_steps: int
    explore_std: float
    max_episode_steps: int

    @property
    def pretrained(self) -> Path:
        return self.pretrained_dir / self.name / "pretrained.d3"

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"max_episode_steps": self.max_episode_steps}


def prepare(a: argparse.Namespace, work: Path) -> Subject:
    """Verify the kept pool, write the candidate's ``pretrained.d3``, fill in the settings."""
    from o2o_select.core.errors import O2OError
    from o2o_select.experiments.expconfig import load_config
    from o2o_select.experiments.keep import load_kept
    from o2o_select.experiments.pipeline import _specs
    from o2o_select.rl.pool import atomic_save_algo, load_policy

    cfg = load_config(a.config)
    kept = load_kept(a.kept)
    by_name = {c.name: c for c in kept.candidates}
    if a.candidate not in by_name:
        raise O2OError(f"--candidate: {a.candidate!r} is not in {kept.folder} ({sorted(by_name)})")
    specs = {s.name: s for s in _specs(cfg)}
    if a.candidate not in specs:
        raise O2OError(f"--candidate: {a.candidate!r} is not a candidate of {a.config}")
    algo = load_policy(by_name[a.candidate].weights)  # the safe .pt + .json, as attach_kept
    pre_dir = work / "pretrained"
    atomic_save_algo(algo, pre_dir / a.candidate / "pretrained.d3")
    limit = a.max_episode_steps or cfg.dataset.max_episode_steps
    if limit is None:
        raise O2OError(f"--max-episode-steps: {a.config} sets no [dataset] max_episode_steps")
    return Subject(
        name=a.candidate,
        spec=specs[a.candidate].to_dict(),
        env_id=kept.env,
        seed=kept.seed,
        dataset=kept.dataset,
        pretrained_dir=pre_dir,
        iterations=a.iterations,
        eval_episodes=a.eval_episodes or cfg.bank.eval_episodes,
        finetune_steps=a.finetune_steps or cfg.bank.finetune_steps,
        explore_std=cfg.bank.explore_std if a.explore_std is None else a.explore_std,
        max_episode_steps=int(limit),
    )


def seeds_of(sub: Subject) -> dict[str, list[int]]:
    """The seeds ``build_candidate`` uses, so the plain script can use the same ones."""
    from o2o_select.rl.live import derive_seed

    arena = derive_seed(sub.seed, "bank", sub.name)
    return {
        "finetune": [derive_seed(arena, "finetune", 0, j) for j in range(sub.iterations + 1)],
        "evaluate": [
            derive_seed(sub.seed, "bank-eval", sub.name, j) for j in range(sub.iterations + 1)
        ],
    }


# -- ours ----------------------------------------------------------------------------------------
def run_ours(sub: Subject, folder: Path) -> dict[str, Any]:
    """``build_candidate`` on a fresh folder, timed per stage."""
    from d3rlpy.algos import QLearningAlgoBase

    import o2o_select.experiments.bankbuild as bb
    import o2o_select.rl.evaluate as ev
    import o2o_select.rl.live as live

    shutil.rmtree(folder, ignore_errors=True)
    clock = StageClock()

    def w(stage: str) -> Callable[[Any], Any]:
        return lambda fn: clock.wrap(fn, stage)

    targets = [
        (QLearningAlgoBase, "fit_online", w("finetune")),
        (ev, "evaluate_episodes", w("evaluate")),
        (live, "atomic_save_algo", w("checkpoint")),
        (live, "atomic_output", lambda fn: clock.wrap_cm(fn, "checkpoint")),
        (live, "sha256_file", w("checkpoint")),
        (live, "atomic_write_text", w("checkpoint")),
        (bb, "atomic_write_text", w("checkpoint")),
        (bb, "_install_pretrained", w("setup")),
        (bb, "_candidate_arena", w("setup")),
        (bb, "_eval_env", w("setup")),
        (live.LiveArena, "_load", w("setup")),
    ]
    with patched(targets):
        t0 = time.perf_counter()
        rec = bb.build_candidate(
            sub.spec,
            str(sub.pretrained_dir),
            str(folder),
            str(sub.dataset),
            sub.env_id,
            sub.seed,
            sub.iterations,
            sub.eval_episodes,
            sub.finetune_steps,
            sub.explore_std,
            0.0,  # the OPE score and v_B rank nothing in a sweep (stages.sweep_task)
            0.0,
            env_kwargs=sub.env_kwargs,
        )
        total = time.perf_counter() - t0
    secs = dict(clock.seconds)
    secs["other"] = total - sum(v for k, v in secs.items() if k != "other")
    return {
        "seconds": {**secs, "total": total},
        "calls": {k: v for k, v in clock.calls.items() if k != "other"},
        "returns": [[float(x) for x in c["returns"]] for c in rec["checkpoints"]],
    }


# -- plain ---------------------------------------------------------------------------------------
def _make_env(env_id: str, limit: int) -> Any:
    import gymnasium as gym

    if "Bullet" in env_id:
        with contextlib.redirect_stdout(io.StringIO()):
            import pybullet_envs_gymnasium  # noqa: F401
    return gym.make(env_id, max_episode_steps=limit)


def _plain_episodes(algo: Any, env: Any, n: int, seed: int) -> list[float]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    returns: list[float] = []
    ret = 0.0
    while len(returns) < n:
        obs, r, term, trunc, _ = env.step(algo.predict(obs[None])[0])
        ret += float(r)
        if term or trunc:
            returns.append(ret)
            ret = 0.0
            if len(returns) < n:
                obs, _ = env.reset()
    return returns


def run_plain(sub: Subject, seeds: dict[str, list[int]], folder: Path) -> dict[str, Any]:
    """The same updates, rollouts and one save per iteration, with d3rlpy and gymnasium only."""
    import d3rlpy
    from d3rlpy.algos import NormalNoise
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer
    from d3rlpy.logging import NoopAdapterFactory
    from d3rlpy.preprocessing import MinMaxActionScaler

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    clock = StageClock()
    t0 = time.perf_counter()
    with clock.timing("setup"):
        algo = d3rlpy.load_learnable(str(sub.pretrained), device="cpu:0")
        with sub.dataset.open("rb") as f:
            data = ReplayBuffer.load(f, InfiniteBuffer())
        buffer = ReplayBuffer(InfiniteBuffer(), episodes=data.episodes)
        train_env = _make_env(sub.env_id, sub.max_episode_steps)
        eval_env = _make_env(sub.env_id, sub.max_episode_steps)
        x = np.stack([np.asarray(e.observations[0], np.float32) for e in data.episodes[:8]])
        explorer = None
        if np.allclose(algo.sample_action(x), algo.sample_action(x)):  # deterministic
            sc = algo.config.action_scaler
            std: Any = sub.explore_std
            if isinstance(sc, MinMaxActionScaler) and sc.minimum is not None:
                std = sub.explore_std * (np.asarray(sc.maximum) - np.asarray(sc.minimum)) / 2
            explorer = NormalNoise(std=std)
    returns = []
    for j in range(sub.iterations + 1):
        if j >= 1:
            with clock.timing("finetune"):
                s = seeds["finetune"][j]
                train_env.reset(seed=s)
                train_env.action_space.seed(s)
                d3rlpy.seed(s)
                # LiveArena.perform_finetune's call, written out again on purpose: the plain
                # side runs no o2o-select code (plain_matches_ours checks they agree).
                algo.fit_online(
                    train_env,
                    buffer=buffer,
                    explorer=explorer,
                    n_steps=sub.finetune_steps,
                    n_steps_per_epoch=sub.finetune_steps,
                    update_interval=1,
                    n_updates=1,
                    update_start_step=0,
                    random_steps=0,
                    logger_adapter=NoopAdapterFactory(),
                    show_progress=False,
                )
            with clock.timing("checkpoint"):
                algo.save(str(folder / f"ft_{j}.d3"))
        with clock.timing("evaluate"):
            returns.append(_plain_episodes(algo, eval_env, sub.eval_episodes, seeds["evaluate"][j]))
    train_env.close()
    eval_env.close()
    total = time.perf_counter() - t0
    secs = dict(clock.seconds)
    secs["other"] = total - sum(v for k, v in secs.items() if k != "other")
    return {
        "seconds": {**secs, "total": total},
        "calls": {k: v for k, v in clock.calls.items() if k != "other"},
        "returns": returns,
    }


# -- Ray -----------------------------------------------------------------------------------------
def _noop_task(k: int) -> int:
    return k


def ray_overhead(n_tasks: int) -> dict[str, Any]:
    """One ``map_tasks`` of ``n_tasks`` trivial tasks: in-process, then 2 Ray workers twice."""
    import ray

    from o2o_select.rl.scale import ScaleConfig, map_tasks

    kws = [{"k": k} for k in range(n_tasks)]
    out: dict[str, Any] = {"tasks": n_tasks, "workers": 2}
    for key, scale in (
        ("in_process_s", ScaleConfig(workers=1)),
        ("ray_cold_s", ScaleConfig(workers=2)),  # includes ray.init
        ("ray_warm_s", ScaleConfig(workers=2)),
    ):
        t0 = time.perf_counter()
        got = map_tasks(_noop_task, kws, scale, "profile-ray", progress=False)
        out[key] = time.perf_counter() - t0
        if got != list(range(n_tasks)):
            raise RuntimeError(f"map_tasks returned {got}")
    ray.shutdown()
    out["warm_per_task_s"] = (out["ray_warm_s"] - out["in_process_s"]) / n_tasks
    return out


# -- vector evaluation ---------------------------------------------------------------------------
def _sequential(algo: Any, env: Any, seeds: list[int]) -> list[float]:
    returns = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(algo.predict(obs[None])[0])
            ret += float(r)
            done = bool(term or trunc)
        returns.append(ret)
    return returns


def _vector(algo: Any, venv: Any, seeds: list[int]) -> list[float]:
    obs, _ = venv.reset(seed=seeds)
    active = np.ones(len(seeds), bool)
    ret = np.zeros(len(seeds))
    while active.any():  # a finished env is autoreset and stepped on; its rewards are masked
        obs, r, term, trunc, _ = venv.step(algo.predict(np.asarray(obs, np.float32)))
        ret[active] += np.asarray(r, float)[active]
        active &= ~(np.asarray(term) | np.asarray(trunc))
    return [float(x) for x in ret]


def _batched(algo: Any, envs: list[Any], seeds: list[int]) -> list[float]:
    obs = [e.reset(seed=s)[0] for e, s in zip(envs, seeds, strict=True)]
    ret = [0.0] * len(envs)
    active = list(range(len(envs)))
    while active:  # only unfinished envs are stepped
        acts = algo.predict(np.stack([np.asarray(obs[i], np.float32) for i in active]))
        still = []
        for i, act in zip(active, acts, strict=True):
            obs[i], r, term, trunc, _ = envs[i].step(act)
            ret[i] += float(r)
            if not (term or trunc):
                still.append(i)
        active = still
    return ret


def vector_eval(sub: Subject, episodes: int, repeats: int) -> dict[str, Any]:
    """Greedy returns of ``episodes`` seeded episodes: sequential, vector env, batched list."""
    import d3rlpy
    import gymnasium as gym

    algo = d3rlpy.load_learnable(str(sub.pretrained), device="cpu:0")
    seeds = [sub.seed * 1000 + k for k in range(episodes)]
    # Made and reset once before timing (a sweep reuses its eval env for every checkpoint);
    # a bullet env loads its scene at the first reset, so that is counted as making it.
    t0 = time.perf_counter()
    env = _make_env(sub.env_id, sub.max_episode_steps)
    env.reset(seed=0)
    make_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    venv = gym.vector.SyncVectorEnv(
        [lambda: _make_env(sub.env_id, sub.max_episode_steps) for _ in range(episodes)]
    )
    venv.reset(seed=0)
    make_vec = time.perf_counter() - t0
    t0 = time.perf_counter()
    envs = [_make_env(sub.env_id, sub.max_episode_steps) for _ in range(episodes)]
    for e in envs:
        e.reset(seed=0)
    make_list = time.perf_counter() - t0
    times: dict[str, list[float]] = {"sequential": [], "vector": [], "batched": []}
    rets: dict[str, list[float]] = {}
    runs: dict[str, Callable[[], list[float]]] = {
        "sequential": lambda: _sequential(algo, env, seeds),
        "vector": lambda: _vector(algo, venv, seeds),
        "batched": lambda: _batched(algo, envs, seeds),
    }
    for r in range(repeats):
        order = list(runs) if r % 2 == 0 else list(runs)[::-1]
        for k in order:
            t0 = time.perf_counter()
            rets[k] = runs[k]()
            times[k].append(time.perf_counter() - t0)
        _say(
            f"vector-eval {r + 1}/{repeats}: "
            + ", ".join(f"{k} {times[k][-1]:.2f} s" for k in runs)
        )
    # A batched forward pass need not round as a one-row pass does (a matrix product, not a
    # vector product): the greedy actions of the first observations, both ways.
    x = np.stack(
        [np.asarray(e.reset(seed=s)[0], np.float32) for e, s in zip(envs, seeds, strict=True)]
    )
    rows = np.stack([algo.predict(x[i : i + 1])[0] for i in range(len(x))])
    action_diff = float(np.max(np.abs(algo.predict(x) - rows)))
    env.close()
    venv.close()
    for e in envs:
        e.close()
    seq = np.asarray(rets["sequential"])
    return {
        "episodes": episodes,
        "seeds": seeds,
        "make_s": {"sequential": make_one, "vector": make_vec, "batched": make_list},
        "seconds": {k: _summary(v) for k, v in times.items()},
        "seconds_all": times,
        "returns": rets,
        "max_abs_diff": {k: float(np.max(np.abs(np.asarray(rets[k]) - seq))) for k in rets},
        "max_rel_diff": {
            k: float(np.max(np.abs(np.asarray(rets[k]) - seq) / np.maximum(np.abs(seq), 1e-12)))
            for k in rets
        },
        "returns_equal": {k: rets[k] == rets["sequential"] for k in rets},
        "batched_action_max_abs_diff": action_diff,
    }


# -- report --------------------------------------------------------------------------------------
def machine() -> dict[str, Any]:
    """What the timings depend on, recorded next to them."""
    import d3rlpy
    import gymnasium
    import torch

    return {
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "loadavg_at_start": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "d3rlpy": d3rlpy.__version__,
        "gymnasium": gymnasium.__version__,
    }


def stage_table(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per stage: ours and plain seconds and the paired ratio ours / plain (min/median/max)."""
    out: dict[str, Any] = {}
    for st in (*STAGES, "total"):
        ours = [p["ours"]["seconds"][st] for p in pairs]
        plain = [p["plain"]["seconds"][st] for p in pairs]
        row: dict[str, Any] = {"ours_s": _summary(ours), "plain_s": _summary(plain)}
        if all(x > 0 for x in plain):
            row["ratio"] = _summary([o / p for o, p in zip(ours, plain, strict=True)])
        out[st] = row
    return out


def _fmt(d: dict[str, float], nd: int = 3) -> str:
    return f"{d['median']:.{nd}f} ({d['min']:.{nd}f}–{d['max']:.{nd}f})"


def markdown(doc: dict[str, Any]) -> str:
    """``profile.md``: the command, the machine, and the tables of ``profile.json``."""
    m, s = doc["machine"], doc["settings"]
    lines = [
        "# Bank sweep profile: ours against plain d3rlpy",
        "",
        "Made by `benchmarks/profile_sweep.py`:",
        "",
        "```bash",
        doc["command"],
        "```",
        "",
        f"Machine: {m['cpu_count']} CPUs (`os.cpu_count()`), torch threads "
        f"{m['torch_threads']}, OMP_NUM_THREADS={m['omp_num_threads']}, load average at "
        f"start {', '.join(f'{x:.2f}' for x in m['loadavg_at_start'])}; {m['platform']}, "
        f"Python {m['python']}, torch {m['torch']}, d3rlpy {m['d3rlpy']}, "
        f"gymnasium {m['gymnasium']}.",
        "",
        "**These figures mean something only if the machine was quiet** (nothing else "
        "running, load average near 0 at the start); rerun there otherwise.",
        "",
        f"Subject: `{s['candidate']}` of `{s['kept']}` on {s['env']} (time limit "
        f"{s['max_episode_steps']}), {s['iterations']} iterations of {s['finetune_steps']} "
        f"fine-tuning steps, {s['eval_episodes']} greedy episodes per checkpoint "
        f"(0..{s['iterations']}), explore_std {s['explore_std']}; {len(doc['pairs'])} of "
        f"{s['repeats']} paired repeats done.",
        "",
    ]
    if doc["pairs"]:
        same = all(p["plain_matches_ours"] for p in doc["pairs"])
        lines += [
            "Seconds per stage, median (min–max) over the repeats; the ratio is the median "
            "of each repeat's ours / plain.",
            "",
            "| stage | ours s | plain s | ours / plain |",
            "|---|---|---|---|",
        ]
        for st, row in doc["stages"].items():
            ratio = _fmt(row["ratio"], 2) if "ratio" in row else "—"
            lines.append(f"| {st} | {_fmt(row['ours_s'])} | {_fmt(row['plain_s'])} | {ratio} |")
        c = doc["pairs"][0]["ours"]["calls"]
        lines += [
            "",
            f"Calls timed in ours (per run): {', '.join(f'{k} {v}' for k, v in c.items())}.",
            f"Plain's evaluation returns equal ours' at every checkpoint: "
            f"{'yes' if same else 'NO: the two did not do the same work'}.",
            "",
        ]
    if doc.get("ray"):
        r = doc["ray"]
        lines += [
            f"Ray: `map_tasks` of {r['tasks']} trivial tasks took {r['in_process_s']:.3f} s "
            f"in-process, {r['ray_cold_s']:.2f} s on {r['workers']} Ray workers from cold "
            f"(`ray.init` included) and {r['ray_warm_s']:.3f} s warm "
            f"({r['warm_per_task_s'] * 1000:.1f} ms per task more than in-process).",
            "",
        ]
    if doc.get("vector_eval"):
        v = doc["vector_eval"]
        lines += [
            f"Greedy evaluation of {v['episodes']} episodes (pretrained policy, seeds "
            f"{v['seeds'][0]}..{v['seeds'][-1]}, one per episode), seconds median (min–max):",
            "",
            "| how | seconds | making the envs s | returns bit-equal sequential's "
            "| max abs diff | max rel diff |",
            "|---|---|---|---|---|---|",
        ]
        for k, t in v["seconds"].items():
            lines.append(
                f"| {k} | {_fmt(t)} | {v['make_s'][k]:.3f} | "
                f"{'yes' if v['returns_equal'][k] else 'no'} | "
                f"{v['max_abs_diff'][k]:.3g} | {v['max_rel_diff'][k]:.3g} |"
            )
        lines += [
            "",
            "`vector`: `gymnasium.vector.SyncVectorEnv`, every copy stepped until the last "
            "episode ends; `batched`: a list of envs, only unfinished ones stepped; both "
            "call `algo.predict` once per step on the stacked observations.  A batched "
            "forward pass rounds differently from a one-row pass (greedy actions of the first "
            f"observations differ by up to {v['batched_action_max_abs_diff']:.3g} here), so "
            "batched returns match sequential ones closely, not bit for bit, and the gap "
            "can grow with the episode length.  Every episode here has its own seed; a "
            "sweep seeds only a checkpoint's first episode.",
            "",
        ]
    if doc.get("cprofile"):
        lines += [f"cProfile of one more (untimed) run of ours: `{doc['cprofile']}`.", ""]
    return "\n".join(lines)


def write(out: Path, doc: dict[str, Any]) -> None:
    """``profile.json`` and ``profile.md``, rewritten after every step."""
    from o2o_select.core.fsutil import atomic_write_text

    atomic_write_text(out / "profile.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(out / "profile.md", markdown(doc))


def main(argv: list[str] | None = None) -> int:
    doc_first = (__doc__ or "").split("\n")[0]
    ap = argparse.ArgumentParser(description=doc_first)
    ap.add_argument(
        "--kept",
        type=Path,
        default=ROOT / "benchmarks/suite-small/kept/HopperBulletEnv-v0-random-s0",
    )
    ap.add_argument("--config", type=Path, default=ROOT / "configs/small.toml")
    ap.add_argument("--candidate", default=DEFAULT_CANDIDATE)
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--finetune-steps", type=int, help="default: the config's [bank]")
    ap.add_argument("--eval-episodes", type=int, help="default: the config's [bank]")
    ap.add_argument("--max-episode-steps", type=int, help="default: the config's [dataset]")
    ap.add_argument("--explore-std", type=float, help="default: the config's [bank]")
    ap.add_argument("--repeats", type=int, default=3, help="paired runs of ours and plain")
    ap.add_argument(
        "--torch-threads", type=int, default=1, help="torch threads (a sweep's Ray task uses 1)"
    )
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray overhead measurement")
    ap.add_argument("--ray-tasks", type=int, default=16)
    ap.add_argument(
        "--vector-eval",
        action="store_true",
        help="also time sequential against vectorised greedy evaluation",
    )
    ap.add_argument("--vector-episodes", type=int, help="default: --eval-episodes")
    ap.add_argument(
        "--cprofile",
        action="store_true",
        help="one more run of ours under cProfile: OUT/ours-cprofile.txt",
    )
    ap.add_argument("--keep-work", action="store_true", help="keep OUT/work (run folders)")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    for k in ("iterations", "repeats", "torch_threads", "ray_tasks"):
        if getattr(a, k) < 1:
            ap.error(f"--{k.replace('_', '-')} must be >= 1")

    import torch

    from o2o_select.core.errors import O2OError
    from o2o_select.rl.pool import quiet_d3rlpy

    torch.set_num_threads(a.torch_threads)
    quiet_d3rlpy()
    out: Path = a.out
    work = out / "work"
    out.mkdir(parents=True, exist_ok=True)
    try:
        sub = prepare(a, work)
    except O2OError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    seeds = seeds_of(sub)
    args = [x for x in (sys.argv[1:] if argv is None else argv)]
    doc: dict[str, Any] = {
        "format": "o2o-sweep-profile/1",
        "command": " ".join(["OMP_NUM_THREADS=1 python benchmarks/profile_sweep.py", *args]),
        "machine": machine(),
        "settings": {
            "kept": _rel(a.kept),
            "candidate": sub.name,
            "env": sub.env_id,
            "seed": sub.seed,
            "iterations": sub.iterations,
            "finetune_steps": sub.finetune_steps,
            "eval_episodes": sub.eval_episodes,
            "max_episode_steps": sub.max_episode_steps,
            "explore_std": sub.explore_std,
            "repeats": a.repeats,
        },
        "pairs": [],
        "stages": {},
    }
    _say(
        f"{sub.name} on {sub.env_id}: {sub.iterations} x {sub.finetune_steps} steps, "
        f"{sub.eval_episodes} episodes per checkpoint, {a.repeats} paired repeats"
    )
    # Warm-up (untimed): imports, the first env and the first forward pass.
    warm_up(sub)
    for r in range(a.repeats):
        got: dict[str, Any] = {}
        order = ("ours", "plain") if r % 2 == 0 else ("plain", "ours")
        for who in order:
            folder = work / f"{who}-{r}"
            got[who] = run_ours(sub, folder) if who == "ours" else run_plain(sub, seeds, folder)
            if not a.keep_work:
                shutil.rmtree(folder, ignore_errors=True)
            s = got[who]["seconds"]
            _say(
                f"repeat {r + 1}/{a.repeats} {who}: total {s['total']:.2f} s ("
                + ", ".join(f"{k} {s[k]:.2f}" for k in STAGES)
                + ")"
            )
        got["first"] = order[0]
        got["plain_matches_ours"] = got["ours"]["returns"] == got["plain"]["returns"]
        doc["pairs"].append(got)
        doc["stages"] = stage_table(doc["pairs"])
        write(out, doc)
    if a.vector_eval:
        doc["vector_eval"] = vector_eval(sub, a.vector_episodes or sub.eval_episodes, a.repeats)
        write(out, doc)
    if not a.no_ray:
        doc["ray"] = ray_overhead(a.ray_tasks)
        _say(
            f"ray: in-process {doc['ray']['in_process_s']:.3f} s, cold "
            f"{doc['ray']['ray_cold_s']:.2f} s, warm {doc['ray']['ray_warm_s']:.3f} s"
        )
        write(out, doc)
    if a.cprofile:
        prof = cProfile.Profile()
        prof.enable()
        run_ours(sub, work / "ours-cprofile")
        prof.disable()
        text = io.StringIO()
        pstats.Stats(prof, stream=text).sort_stats("cumulative").print_stats(40)
        (out / "ours-cprofile.txt").write_text(text.getvalue())
        doc["cprofile"] = "ours-cprofile.txt"
        write(out, doc)
    if not a.keep_work:
        shutil.rmtree(work, ignore_errors=True)
    _say(f"wrote {out / 'profile.json'} and {out / 'profile.md'}")
    return 0


def warm_up(sub: Subject) -> None:
    """Imports, one env reset and step, one forward pass: paid before anything is timed."""
    import d3rlpy

    algo = d3rlpy.load_learnable(str(sub.pretrained), device="cpu:0")
    env = _make_env(sub.env_id, sub.max_episode_steps)
    obs, _ = env.reset(seed=0)
    env.step(algo.predict(obs[None])[0])
    env.close()
    import o2o_select.experiments.bankbuild  # noqa: F401


if __name__ == "__main__":
    sys.exit(main())

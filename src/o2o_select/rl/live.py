"""The live arena: real d3rlpy candidates fine-tuned and evaluated in a real env.

Every fine-tuning iteration is checkpointed (``out_dir/<name>/ft_{j}.d3``, the
online episodes it added in ``ft_{j}.buffer.h5``, and ``ft_{j}.json`` written
last as the commit mark), so candidates can be dropped from memory and
reloaded, and a resumed run continues from ``ft_j`` exactly.

Seeding: fine-tuning iteration ``j`` of candidate ``i`` reseeds d3rlpy, the
training env and its action space from ``(seed, i, j)``; the ``k``-th
evaluation of any checkpoint resets the evaluation env with a seed from
``(seed, k)`` -- common random numbers across candidates.  Results therefore do
not depend on the order a strategy visits candidates, nor on resuming.
Because each operation reseeds, one training env and one evaluation env serve
all candidates.
"""

from __future__ import annotations

import json
import time
import zlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from o2o_select.core.arena import Arena, CandidateInfo, Evaluation
from o2o_select.core.checks import check_positive_int, is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import (
    atomic_output,
    atomic_write_text,
    check_regular_file,
    copy_checked,
    sha256_file,
)
from o2o_select.core.ledger import BudgetLedger
from o2o_select.rl import EXPLORE_STD
from o2o_select.rl.envs import checked_env, make_env
from o2o_select.rl.evaluate import EvalResult, StepCounter, evaluate_transitions
from o2o_select.rl.ope import behavior_value as _behavior_value
from o2o_select.rl.ope import load_ope
from o2o_select.rl.pool import (
    CandidateFiles,
    CandidateSpec,
    CheckpointLayout,
    atomic_save_algo,
    hparams,
    load_d3,
    load_dataset_arg,
    quiet_d3rlpy,
)


def derive_seed(seed: int, *keys: int | str) -> int:
    """A 32-bit seed derived from ``seed`` and ``keys`` (stable across runs)."""
    words = [int(seed) & 0xFFFFFFFF, (int(seed) >> 32) & 0xFFFFFFFF]
    for k in keys:
        words.append(zlib.crc32(k.encode()) if isinstance(k, str) else int(k) & 0xFFFFFFFF)
    return int(np.random.SeedSequence(words).generate_state(1)[0])


@dataclass
class _Live:
    """A candidate in memory: its algo at checkpoint ``j`` and its replay buffer."""

    algo: Any
    buffer: Any
    j: int
    deterministic: bool


def _drop_dangling_row(buffer: Any) -> None:
    """Forget a one-row episode left open by ``fit_online``'s final clip.

    ``clip_episode`` ignores an episode with no transition yet (a single
    observation), so the next ``fit_online`` would glue that stale observation
    to its first one.  Restored buffers never contain it, so drop it here too.
    """
    w = getattr(buffer, "_writer", None)
    ep = getattr(w, "_active_episode", None)
    if w is None or ep is None or ep.size() == 0:
        return
    w._active_episode = type(ep)(
        w._preprocessor,
        cache_size=w._cache_size,
        observation_signature=w._observation_signature,
        action_signature=w._action_signature,
        reward_signature=w._reward_signature,
    )


class LiveArena(Arena):
    """Pretrained d3rlpy candidates, fine-tuned online with ``fit_online``.

    Parameters
    ----------
    specs
        The candidates; ``out_dir/<name>/pretrained.d3`` must exist for each.
    dataset
        The offline dataset (or a ``ReplayBuffer.dump`` path); each candidate's
        replay buffer starts as a copy of it and grows with its online episodes.
    env_id
        The environment: a gymnasium id or factory path (made with
        :func:`make_env`), a gymnasium env object (it serves both fine-tuning
        and evaluation: every operation reseeds it), or a factory called with
        no arguments (called twice: a training env and an evaluation env).
    ope
        OPE estimates, one per spec; read from ``ope.json`` (``ope_key``) if None.
    behavior_value
        ``v_B``; the dataset's mean episode return if None.
    random_value
        A uniform-random policy's mean return (from the dataset's provenance), if known.
    explore_std
        Std of the Gaussian noise added for algorithms whose ``sample_action``
        is deterministic (ReBRAC, TD3+BC...), relative to the half action range.
    max_loaded
        Candidates kept in memory at once; others are reloaded from checkpoints.
    probe_states
        If > 0, sample that many dataset states and give every candidate its
        pretrained greedy actions on them (``CandidateInfo.probe_actions``),
        for strategies that compare policies by behaviour.
    """

    def __init__(
        self,
        specs: Sequence[CandidateSpec],
        dataset: Any,
        env_id: str | Any,
        out_dir: str | Path,
        *,
        finetune_steps: int,
        eval_steps: int,
        ledger: BudgetLedger,
        seed: int,
        ope: Sequence[float] | None = None,
        ope_key: str = "fqe",
        behavior_value: float | None = None,
        random_value: float | None = None,
        device: str = "cpu:0",
        explore_std: float = EXPLORE_STD,
        max_loaded: int = 2,
        env_kwargs: dict[str, Any] | None = None,
        probe_states: int = 0,
    ) -> None:
        quiet_d3rlpy()
        for what, v in (
            ("finetune_steps", finetune_steps),
            ("eval_steps", eval_steps),
            ("max_loaded", max_loaded),
        ):
            check_positive_int(v, what)
        self.specs = list(specs)
        self.out_dir = Path(out_dir)
        self.layout = CheckpointLayout(self.out_dir)
        if not self.specs:
            raise O2OError("a live arena needs at least one candidate")
        if ope is not None and len(ope) != len(self.specs):
            raise O2OError(f"got {len(ope)} OPE estimates for {len(self.specs)} candidates")
        for s in self.specs:
            p = self.layout.candidate(s.name).policy(0)
            if not p.is_file():
                raise O2OError(
                    f"candidate {s.name!r}: no pretrained checkpoint at {p}; pretrain first"
                )
        self.dataset = load_dataset_arg(dataset)
        scores = (
            list(ope)
            if ope is not None
            else [load_ope(self.out_dir, s.name, ope_key) for s in self.specs]
        )
        probes: list[tuple[float, ...] | None] = [None] * len(self.specs)
        if probe_states:
            from o2o_select.rl.probes import probe_actions, probe_sample

            states = probe_sample(self.dataset, probe_states, int(seed))
            probes = [
                tuple(
                    x
                    for row in probe_actions(self.layout.candidate(s.name).policy(0), states)
                    for x in row
                )
                for s in self.specs
            ]
        infos = [
            CandidateInfo(i, s.name, float(scores[i]), s.algo, hparams(s), probes[i])
            for i, s in enumerate(self.specs)
        ]
        vb = _behavior_value(self.dataset) if behavior_value is None else float(behavior_value)
        super().__init__(infos, vb, finetune_steps, eval_steps, ledger)
        self.env_id = env_id if isinstance(env_id, str) else type(env_id).__name__
        #: A uniform-random policy's mean return, if known (strategies may use it).
        self.random_value = None if random_value is None else float(random_value)
        self.seed = int(seed)
        self.device = device
        self.explore_std = float(explore_std)
        self.max_loaded = max_loaded
        kw = env_kwargs or {}
        train, ev = derive_seed(self.seed, "train-env"), derive_seed(self.seed, "eval-env")
        self._own_envs = isinstance(env_id, str) or not isinstance(env_id, gym.Env)
        if isinstance(env_id, str):
            envs = make_env(env_id, train, **kw), make_env(env_id, ev, **kw)
        elif isinstance(env_id, gym.Env):
            envs = checked_env(env_id, self.env_id, train), env_id
        elif callable(env_id):
            envs = _made(env_id, train), _made(env_id, ev)
        else:
            raise O2OError(
                f"env must be a gymnasium id, a gymnasium env or a factory, "
                f"got {type(env_id).__name__}"
            )
        self._train_env = StepCounter(envs[0])
        self._eval_env = StepCounter(envs[1])
        self._loaded: OrderedDict[int, _Live] = OrderedDict()
        self._eval_count: dict[tuple[int, int], int] = {}
        self._last_train: dict[int, dict[str, list[Any]]] = {}
        self._last_eval: dict[int, EvalResult] = {}

    # -- counters -----------------------------------------------------------------
    @property
    def env_steps(self) -> int:
        """``env.step`` calls actually made (training plus evaluation env)."""
        return self._train_env.steps + self._eval_env.steps

    @property
    def env_steps_by_kind(self) -> dict[str, int]:
        """``{"finetune": ..., "evaluate": ...}`` env steps."""
        return {"finetune": self._train_env.steps, "evaluate": self._eval_env.steps}

    # -- files ----------------------------------------------------------------------
    def _files(self, i: int) -> CandidateFiles:
        return self.layout.candidate(self.specs[i].name)

    def _dir(self, i: int) -> Path:
        return self._files(i).folder

    def checkpoint_path(self, i: int, j: int) -> Path:
        """The ``.d3`` of ``pi^i_j`` (``pretrained.d3`` for ``j = 0``)."""
        return self._files(i).policy(j)

    def _meta_path(self, i: int, j: int) -> Path:
        return self._files(i).record(j)

    def _buffer_path(self, i: int, j: int) -> Path:
        return self._files(i).buffer(j)

    def _read_meta(self, i: int, j: int) -> dict[str, Any]:
        p = self._meta_path(i, j)
        try:
            meta = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise O2OError(
                f"candidate {self.specs[i].name!r}: checkpoint {j} unusable: {p} ({e})"
            ) from None
        if not isinstance(meta, dict):
            raise O2OError(f"{p}: not a checkpoint record")
        return meta

    def latest_checkpoint(self, i: int) -> int:
        """The highest ``j`` with a complete ``ft_1 .. ft_j`` chain on disk (0 if none)."""
        return self._files(i).latest()

    # -- loading ---------------------------------------------------------------------
    def _state(self, i: int) -> _Live:
        j = self._checkpoint[i]
        st = self._loaded.get(i)
        if st is not None and st.j == j:
            self._loaded.move_to_end(i)
            return st
        st = self._load(i, j)
        self._loaded[i] = st
        self._loaded.move_to_end(i)
        while len(self._loaded) > self.max_loaded:
            self._loaded.popitem(last=False)  # on disk already: every op checkpoints
        return st

    def _load(self, i: int, j: int) -> _Live:
        from d3rlpy.dataset import Episode, InfiniteBuffer, ReplayBuffer
        from d3rlpy.dataset.io import load as load_episodes

        name = self.specs[i].name
        ckpt = self.checkpoint_path(i, j)
        # a pretrained .d3 made elsewhere may come without meta.json
        meta = self._read_meta(i, j) if j > 0 or self._meta_path(i, 0).is_file() else {}
        if not ckpt.is_file():
            raise O2OError(f"candidate {name!r}: checkpoint {ckpt} does not exist")
        algo = load_d3(ckpt, self.device, required=True)
        # the gradient-step counter is not in .d3 files; it drives target/actor update phases
        algo.set_grad_step(int(meta.get("grad_step", 0)))
        buffer = ReplayBuffer(InfiniteBuffer(), episodes=self.dataset.episodes)
        for k in range(1, j + 1):
            km = self._read_meta(i, k)
            if int(km.get("n_online_episodes", 0)) == 0:
                continue
            for ep in self._online_episodes(i, k, km, Episode, load_episodes):
                buffer.append_episode(ep)
        return _Live(algo, buffer, j, self._deterministic(algo))

    def _online_episodes(
        self, i: int, k: int, meta: dict[str, Any], episode_cls: Any, load_episodes: Any
    ) -> list[Any]:
        """The online episodes of ``ft_k.buffer.h5``, checked against the record ``ft_k.json``.

        The record (written last, after the buffer) holds the buffer's sha256 and its
        episode and transition counts, so a foreign, older or damaged buffer is refused
        instead of being resumed on.
        """
        name = self.specs[i].name
        bp = self._buffer_path(i, k)

        def bad(why: str) -> O2OError:
            return O2OError(f"candidate {name!r}: online buffer {bp} {why}; start the run again")

        try:
            check_regular_file(bp, "online buffer")
            digest = sha256_file(bp)
        except O2OError as e:
            raise bad(f"unusable ({e})") from None
        except OSError as e:
            raise bad(f"unreadable ({e.strerror or e})") from None
        want = meta.get("buffer_sha256")
        if want is not None and digest != want:
            raise bad(f"differs from the one recorded in {self._meta_path(i, k).name}")
        try:
            with bp.open("rb") as f:
                eps = list(load_episodes(episode_cls, f))
        except Exception as e:  # h5py/d3rlpy raise KeyError, OSError, ValueError, ...
            raise bad(f"is not a d3rlpy episode file ({type(e).__name__}: {e})") from None
        n_eps = len(eps)
        n_tr = sum(int(e.transition_count) for e in eps)
        if n_eps != meta.get("n_online_episodes") or n_tr != meta.get("n_online_transitions"):
            raise bad(
                f"holds {n_eps} episodes / {n_tr} transitions, its record "
                f"{meta.get('n_online_episodes')!r} / {meta.get('n_online_transitions')!r}"
            )
        return eps

    def _deterministic(self, algo: Any) -> bool:
        """Whether ``sample_action`` adds no noise (then an explorer is needed)."""
        eps = self.dataset.episodes[:8]
        x = np.stack([np.asarray(e.observations[0], np.float32) for e in eps])
        return bool(np.allclose(algo.sample_action(x), algo.sample_action(x)))

    def needs_explorer(self, i: int) -> bool:
        """Whether candidate ``i`` is fine-tuned with Gaussian exploration noise."""
        return self._state(i).deterministic

    def _explorer(self, algo: Any) -> Any:
        from d3rlpy.algos import NormalNoise
        from d3rlpy.preprocessing import MinMaxActionScaler

        sc = algo.config.action_scaler
        if isinstance(sc, MinMaxActionScaler) and sc.minimum is not None and sc.maximum is not None:
            std: Any = self.explore_std * (np.asarray(sc.maximum) - np.asarray(sc.minimum)) / 2
        else:
            std = self.explore_std
        return NormalNoise(std=std)

    # -- hooks -------------------------------------------------------------------------
    def perform_finetune(self, i: int) -> None:
        import d3rlpy
        from d3rlpy.dataset.io import dump as dump_episodes
        from d3rlpy.logging import NoopAdapterFactory

        st = self._state(i)
        j = st.j + 1
        try:
            t0 = time.perf_counter()
            s = derive_seed(self.seed, "finetune", i, j)
            env = self._train_env
            env.reset(seed=s)  # fit_online's own unseeded reset then continues this stream
            env.action_space.seed(s)
            d3rlpy.seed(s)
            env.clear_episodes()
            n_eps, before = len(st.buffer.episodes), env.steps
            st.algo.fit_online(
                env,
                buffer=st.buffer,
                explorer=self._explorer(st.algo) if st.deterministic else None,
                n_steps=self.finetune_steps,
                n_steps_per_epoch=self.finetune_steps,
                update_interval=1,
                n_updates=1,
                update_start_step=0,
                random_steps=0,
                logger_adapter=NoopAdapterFactory(),
                show_progress=False,
            )
            done = env.steps - before
            if done != self.finetune_steps:  # pragma: no cover - guards a d3rlpy behaviour change
                raise RuntimeError(f"fit_online made {done} env steps, asked {self.finetune_steps}")
            _drop_dangling_row(st.buffer)
            new_eps = list(st.buffer.episodes[n_eps:])
            d = self._dir(i)
            buffer_sha256 = None
            if new_eps:
                bp = self._buffer_path(i, j)
                with atomic_output(bp, "w+b") as f:  # h5py reads back while writing
                    dump_episodes(new_eps, f)
                buffer_sha256 = sha256_file(bp)  # verified when a resume loads it
            atomic_save_algo(st.algo, self.checkpoint_path(i, j))
            train: dict[str, list[Any]] = {
                "returns": list(env.episode_returns),
                "lengths": list(env.episode_lengths),
            }
            meta = {
                "format": "o2o-finetuned/1",
                "candidate": self.specs[i].name,
                "checkpoint": j,
                "grad_step": int(st.algo.grad_step),
                "env_steps": int(done),
                "seed": s,
                "explorer_std": self.explore_std if st.deterministic else None,
                "n_online_episodes": len(new_eps),
                "n_online_transitions": int(sum(e.transition_count for e in new_eps)),
                "buffer_sha256": buffer_sha256,
                "train": train,
                "wall_s": round(time.perf_counter() - t0, 3),
            }
            d.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self._meta_path(i, j), json.dumps(meta, indent=2) + "\n")
        except BaseException:
            self._loaded.pop(i, None)  # half-trained: reload from disk next time
            raise
        st.j = j
        self._last_train[i] = train

    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        st = self._state(i)
        k = self._eval_count.get((i, j), 0)
        self._eval_count[(i, j)] = k + 1
        res = evaluate_transitions(
            st.algo, self._eval_env, steps, derive_seed(self.seed, "eval", k)
        )
        self._last_eval[i] = res
        sd = float(np.std(res.returns)) if res.returns else 0.0
        return Evaluation(i, j, float(res.estimate), int(res.n_episodes), steps, sd)

    def replay_evaluate(self, i: int, j: int, steps: int) -> None:
        """Resume: count a journaled evaluation so later ones get the seeds they would have."""
        self._eval_count[(i, j)] = self._eval_count.get((i, j), 0) + 1

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        """Returns of the exploration episodes completed while fine-tuning ``pi^i_j``."""
        if j < 1:
            return ()
        return tuple(float(x) for x in self.train_episodes(i, j).get("returns", ()))

    # -- results, resume, export ---------------------------------------------------------
    def last_train_episodes(self, i: int) -> dict[str, list[Any]] | None:
        """Exploration episodes completed in candidate ``i``'s latest fine-tuning iteration.

        ``{"returns": [...], "lengths": [...]}``, or ``None`` before any.
        """
        return self._last_train.get(i)

    def train_episodes(self, i: int, j: int) -> dict[str, list[Any]]:
        """Exploration episodes of the iteration that produced ``pi^i_j`` (``j >= 1``)."""
        if j < 1:
            raise O2OError(f"checkpoint {j} was not produced by fine-tuning")
        return dict(self._read_meta(i, j)["train"])

    def last_evaluation(self, i: int) -> EvalResult | None:
        """The full result of candidate ``i``'s latest evaluation."""
        return self._last_eval.get(i)

    def algo(self, i: int) -> Any:
        """Candidate ``i``'s d3rlpy algorithm at its current checkpoint."""
        return self._state(i).algo

    def restore(self, i: int, j: int) -> None:
        """Put candidate ``i`` at checkpoint ``j`` (weights, grad step and buffer).

        Raises
        ------
        O2OError
            If ``ft_1 .. ft_j`` are not all on disk.
        """
        if not is_int(j, 0):
            raise O2OError(f"checkpoint index must be a non-negative integer, got {j!r}")
        latest = self.latest_checkpoint(i)
        if j > latest:
            raise O2OError(
                f"candidate {self.specs[i].name!r}: checkpoint {j} not on disk "
                f"(complete up to {latest}) in {self._dir(i)}"
            )
        self._loaded.pop(i, None)
        self._checkpoint[i] = j
        self._state(i)
        self._last_train.pop(i, None)
        if j >= 1:
            self._last_train[i] = self.train_episodes(i, j)

    def _restored(self, i: int, j: int) -> None:
        """Resume hook: the journal puts candidate ``i`` at ``j``; load it lazily on next use."""
        latest = self.latest_checkpoint(i)
        if j > latest:
            raise O2OError(
                f"candidate {self.specs[i].name!r}: the journal says checkpoint {j} but "
                f"only {latest} are complete in {self._dir(i)}"
            )
        self._loaded.pop(i, None)
        self._last_train.pop(i, None)
        if j >= 1:
            self._last_train[i] = self.train_episodes(i, j)

    def export(self, i: int, j: int, path: str | Path) -> Path:
        """Copy ``pi^i_j``'s checkpoint to ``path`` (loadable by ``d3rlpy.load_learnable``)."""
        src = self.checkpoint_path(i, j)
        if not src.is_file():
            raise O2OError(f"candidate {self.specs[i].name!r}: checkpoint {src} does not exist")
        return copy_checked(src, path)

    def close(self) -> None:
        """Drop loaded candidates; close the environments this arena made.

        An env object the caller gave stays open (it is the caller's).
        """
        self._loaded.clear()
        if self._own_envs:
            self._train_env.close()
            self._eval_env.close()


def _made(factory: Any, seed: int) -> Any:
    """``factory()``, checked to be a continuous-action gymnasium env and seeded."""
    try:
        env = factory()
    except Exception as e:  # noqa: BLE001 - the factory is the user's code
        raise O2OError(
            f"env factory {getattr(factory, '__name__', factory)!r} raised "
            f"{type(e).__name__}: {e}".replace("\n", " ")
        ) from None
    if not isinstance(env, gym.Env):
        raise O2OError(
            f"env factory {getattr(factory, '__name__', factory)!r} returned a "
            f"{type(env).__name__}, not a gymnasium env"
        )
    return checked_env(env, getattr(factory, "__name__", "factory"), seed)

"""``o2o experiment``: the paper's Section 4 as one resumable, content-keyed pipeline.

For each (env, dataset kind, seed) of a config: dataset -> pool pretraining ->
OPE -> curve bank (every candidate fine-tuned J iterations, M evaluation
episodes per checkpoint, ``train`` blocks and probe actions recorded); then
the replay of every strategy at every budget, Tables 1 and 2, Figure-2 plots
and one results page (:mod:`o2o_select.experiments.results_page`).

Every task of every pair goes into one schedule (:func:`o2o_select.rl.scale.run_graph`):
a cluster builds many pairs at once, a 2-core machine runs two tasks at a
time.  Stage outputs live in folders named by the hash of the config slice
that determines them (:mod:`o2o_select.experiments.expconfig`), so a killed
experiment resumes where it stopped and a changed setting reruns only the
stages downstream of it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from o2o_select.core.errors import O2OError
from o2o_select.experiments import costs, stages
from o2o_select.experiments.expconfig import (
    ExperimentConfig,
    bank_key,
    dataset_key,
    ope_stage_key,
    pool_key,
    sweep_key,
)
from o2o_select.experiments.measured import info_seconds
from o2o_select.experiments.stages import Pair
from o2o_select.logging import get_logger
from o2o_select.rl.scale import GraphTask, ScaleConfig, run_graph

STAGES = ("dataset", "pretrain", "ope", "sweep", "assemble")
_SHORT = 12


#: Progress lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info


# -- layout -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """Where each stage of an experiment folder keeps its output."""

    root: Path
    cfg: ExperimentConfig

    def dataset_dir(self, env: str, seed: int) -> Path:
        """Folder of the datasets of ``env`` and ``seed`` (named by their config key)."""
        return self.root / "datasets" / f"{env}-s{seed}-{dataset_key(self.cfg, env, seed)[:_SHORT]}"

    def offline_dir(self, p: Pair) -> Path:
        """Folder of pair ``p``'s pretrained pool and its OPE (named by the pool's key)."""
        return (
            self.root
            / "offline"
            / f"{p.label}-{pool_key(self.cfg, p.env, p.kind, p.seed)[:_SHORT]}"
        )

    def candidates_dir(self, p: Pair) -> Path:
        """Folder of pair ``p``'s pretrained candidates."""
        return self.offline_dir(p) / "candidates"

    def bank_dir(self, p: Pair) -> Path:
        """Folder of pair ``p``'s sweep and curve bank (named by the sweep's key)."""
        return (
            self.root / "banks" / f"{p.label}-{sweep_key(self.cfg, p.env, p.kind, p.seed)[:_SHORT]}"
        )

    def bank_file(self, p: Pair) -> Path:
        """Pair ``p``'s curve bank file, ``bank.json.gz``."""
        return self.bank_dir(p) / "bank.json.gz"

    def buffer(self, p: Pair) -> Path:
        """Pair ``p``'s dataset, as a d3rlpy buffer file."""
        return self.dataset_dir(p.env, p.seed) / f"{p.kind}.d3buf"


# -- the graph ----------------------------------------------------------------------------------
@dataclass
class StagePlan:
    """What one stage has and will do."""

    total: int = 0
    done: int = 0
    grad_steps: int = 0
    env_steps: int = 0
    cpu_s: float = 0.0
    #: Finished tasks whose marker records their CPU seconds: how many, the seconds they
    #: took, and what the estimate would have charged them (the estimate's calibration).
    timed: int = 0
    spent_cpu_s: float = 0.0
    estimated_spent_s: float = 0.0

    @property
    def todo(self) -> int:
        """Tasks of the stage still to run."""
        return self.total - self.done


@dataclass
class Graph:
    """The tasks still to run, and the plan of every stage (done ones included)."""

    tasks: list[GraphTask]
    plan: dict[str, StagePlan] = field(default_factory=lambda: {s: StagePlan() for s in STAGES})
    pairs: list[Pair] = field(default_factory=list)


def select_pairs(cfg: ExperimentConfig, only: list[str] | None) -> list[Pair]:
    """The config's pairs, or those matching ``--only`` (``ENV:KIND`` or ``ENV:KIND:SEED``)."""
    pairs = [Pair(e, k, s) for e, k, s in cfg.triples()]
    if not only:
        return pairs
    keep = []
    for sel in only:
        parts = sel.split(":")
        if len(parts) not in (2, 3):
            raise O2OError(f"--only {sel!r}: expected ENV:KIND or ENV:KIND:SEED")
        match = [
            p
            for p in pairs
            if p.env == parts[0]
            and p.kind == parts[1]
            and (len(parts) == 2 or str(p.seed) == parts[2])
        ]
        if not match:
            raise O2OError(
                f"--only {sel!r}: no such pair in {cfg.source or cfg.name} "
                f"(pairs look like {pairs[0].env}:{pairs[0].kind})"
            )
        keep.extend(match)
    return list(dict.fromkeys(keep))


def _specs(cfg: ExperimentConfig) -> list[Any]:
    from o2o_select.rl.pool import default_grid

    ov: dict[str, Any] = {}
    if cfg.pool.hidden_units is not None:
        ov["hidden_units"] = list(cfg.pool.hidden_units)
    if cfg.pool.batch_size is not None:
        ov["batch_size"] = cfg.pool.batch_size
    return default_grid(cfg.pool.algos, overrides=ov)


def _env_facts(envs: list[str], max_episode_steps: int | None) -> dict[str, dict[str, Any]]:
    """Action bounds and time limit of each env (an unknown env fails here, before any work)."""
    from o2o_select.rl.envs import make_env
    from o2o_select.rl.pool import env_action_bounds

    out = {}
    for e in envs:
        env = make_env(e, **stages.env_kwargs(max_episode_steps))
        try:
            limit = getattr(env.spec, "max_episode_steps", None)
            if limit is None:
                raise O2OError(
                    f"[suite] envs: {e!r} has no time limit; set [dataset] max_episode_steps"
                )
            out[e] = {"bounds": env_action_bounds(env), "limit": int(limit)}
        finally:
            env.close()
    return out


@dataclass
class _GraphBuilder:
    """A graph being built: each task is added after those of its dependencies still to run."""

    cfg: ExperimentConfig
    lay: Layout
    g: Graph
    facts: dict[str, dict[str, Any]]
    specs: list[Any]
    device: str
    #: Keys of the tasks to run; finished stages are no dependency.
    queued: set[str] = field(default_factory=set)

    def add(
        self,
        stage: str,
        key: str,
        done: dict[str, Any] | None,
        fn: Any,
        kw: dict[str, Any],
        deps: list[str],
        grad: int,
        env_steps: int,
        cpu_s: float,
    ) -> None:
        """Count the task in its stage's plan; queue it (with its costs) unless it is done.

        ``done`` is the task's marker info (None: not done); it gives the CPU seconds the
        task took, if it recorded them.
        """
        sp = self.g.plan[stage]
        sp.total += 1
        if done is not None:
            sp.done += 1
            took = info_seconds(done)
            if took.timed:
                sp.timed += 1
                sp.spent_cpu_s += took.cpu_s
                sp.estimated_spent_s += cpu_s
            return
        sp.grad_steps += grad
        sp.env_steps += env_steps
        sp.cpu_s += cpu_s
        self.g.tasks.append(
            GraphTask(key, stage, fn, kw, tuple(x for x in deps if x in self.queued))
        )
        self.queued.add(key)

    def add_dataset(self, env: str, seed: int) -> None:
        """The task making the datasets of every kind of ``env`` at ``seed``."""
        d = self.cfg.dataset_for(env)
        dk = dataset_key(self.cfg, env, seed)
        folder = self.lay.dataset_dir(env, seed)
        kinds = list(self.cfg.suite.kinds)
        needs_sac = any(k != "random" for k in kinds)
        sac = d.sac_steps if needs_sac else 0
        env_steps = sac + d.n_transitions * len(kinds)
        self.add(
            "dataset",
            f"dataset:{env}:{seed}",
            stages.read_marker(folder, dk),
            stages.dataset_task,
            dict(
                env=env,
                seed=seed,
                kinds=kinds,
                settings=asdict(d),
                folder=str(folder),
                key=dk,
            ),
            [],
            sac,
            env_steps,
            costs.dataset_seconds(d, len(kinds), env),
        )

    def add_pair(self, p: Pair) -> None:
        """Pair ``p``'s tasks: per candidate pretrain, OPE and sweep, then the bank's assembly."""
        pool = pool_key(self.cfg, p.env, p.kind, p.seed)
        ope = ope_stage_key(self.cfg, p.env, p.kind, p.seed)
        sweep = sweep_key(self.cfg, p.env, p.kind, p.seed)
        bk = bank_key(self.cfg, p.env, p.kind, p.seed)
        deps = []
        for k, s in enumerate(self.specs):
            pk = self.add_pretrain(p, k, s, pool)
            # OPE and the sweep both need only the pretrained candidate: a new OPE
            # re-estimates and re-assembles, it does not fine-tune again.
            deps.append(self.add_ope(p, k, s, ope, pk))
            deps.append(self.add_sweep(p, s, sweep, pk))
        self.add_assemble(p, {"pool": pool, "ope": ope, "sweep": sweep}, bk, deps)

    def add_pretrain(self, p: Pair, k: int, s: Any, ok: str) -> str:
        """Candidate ``s`` (the ``k``-th) pretrained on the pair's dataset; returns its key."""
        pc = self.cfg.pool
        return self.add_offline(
            "pretrain",
            stages.pretrain_task,
            p,
            k,
            s,
            ok,
            f"dataset:{p.env}:{p.seed}",
            pc.pretrain_steps,
            costs.fit_seconds(s, pc.pretrain_steps, "offline"),
            spec=s.to_dict(),
            action_bounds=self.facts[p.env]["bounds"],
        )

    def add_ope(self, p: Pair, k: int, s: Any, ok: str, pk: str) -> str:
        """The OPE of candidate ``s`` (the ``k``-th), after its pretraining ``pk``; its key."""
        pc = self.cfg.pool
        return self.add_offline(
            "ope",
            stages.ope_task,
            p,
            k,
            s,
            ok,
            pk,
            pc.ope_steps,
            costs.fqe_seconds(pc, pc.ope_steps),
            name=s.name,
            fqe_hidden=list(pc.fqe_hidden),
        )

    def add_offline(
        self,
        stage: str,
        fn: Any,
        p: Pair,
        k: int,
        s: Any,
        ok: str,
        dep: str,
        n_steps: int,
        cpu_s: float,
        **own: Any,
    ) -> str:
        """The ``k``-th candidate ``s``'s task of offline stage ``stage`` after ``dep``; its key."""
        cdir = self.lay.candidates_dir(p)
        key = f"{stage}:{p.label}:{s.name}"
        kw = dict(
            own,
            buffer_path=str(self.lay.buffer(p)),
            n_steps=n_steps,
            candidates=str(cdir),
            seed=p.seed + k,
            key=ok,
            device=self.device,
        )
        done = stages.read_marker(cdir / s.name, ok, stage)
        self.add(stage, key, done, fn, kw, [dep], n_steps, 0, cpu_s)
        return key

    def add_sweep(self, p: Pair, s: Any, bk: str, pk: str) -> str:
        """Candidate ``s`` fine-tuned and evaluated J times, after its pretraining ``pk``."""
        cfg, b, bdir = self.cfg, self.cfg.bank, self.lay.bank_dir(p)
        wk = f"sweep:{p.label}:{s.name}"
        ft = b.iterations * b.finetune_steps
        ev = (b.iterations + 1) * b.eval_episodes * self.facts[p.env]["limit"]
        self.add(
            "sweep",
            wk,
            stages.read_marker(bdir / "records", bk, s.name),
            stages.sweep_task,
            dict(
                spec=s.to_dict(),
                candidates=str(self.lay.candidates_dir(p)),
                bank_folder=str(bdir),
                buffer_path=str(self.lay.buffer(p)),
                env=p.env,
                kind=p.kind,
                seed=p.seed,
                bank=asdict(b),
                dataset_folder=str(self.lay.dataset_dir(p.env, p.seed)),
                max_episode_steps=cfg.dataset.max_episode_steps,
                key=bk,
            ),
            [pk],
            ft,
            ft + ev,
            costs.fit_seconds(s, ft, "online") + costs.eval_seconds(ev),
        )
        return wk

    def add_assemble(self, p: Pair, keys: dict[str, str], bk: str, deps: list[str]) -> None:
        """The pair's bank assembled from its candidates' OPE and sweeps (tasks ``deps``)."""
        cfg, bdir = self.cfg, self.lay.bank_dir(p)
        provenance = {
            "tool": "o2o experiment",
            "experiment": cfg.name,
            "config": cfg.to_dict(),
            "stage_keys": {"dataset": dataset_key(cfg, p.env, p.seed), **keys, "bank": bk},
            "versions": _versions(),
        }
        self.add(
            "assemble",
            f"assemble:{p.label}",
            stages.read_marker(bdir, bk),
            stages.assemble_task,
            dict(
                pair={"env": p.env, "kind": p.kind, "seed": p.seed},
                specs=[s.to_dict() for s in self.specs],
                candidates=str(self.lay.candidates_dir(p)),
                bank_folder=str(bdir),
                buffer_path=str(self.lay.buffer(p)),
                dataset_folder=str(self.lay.dataset_dir(p.env, p.seed)),
                provenance=provenance,
                bank=asdict(cfg.bank),
                ope_key=cfg.pool.ope_key,
                key=bk,
            ),
            deps,
            0,
            0,
            len(self.specs) * 0.5,
        )


def build_graph(
    cfg: ExperimentConfig,
    root: Path,
    pairs: list[Pair],
    scale: ScaleConfig | None = None,
) -> Graph:
    """Every task the pairs still need, after their dependencies, with the plan of each stage."""
    scale = scale or ScaleConfig(workers=1)
    lay = Layout(root, cfg)
    facts = _env_facts(sorted({p.env for p in pairs}), cfg.dataset.max_episode_steps)
    specs = _specs(cfg)
    g = Graph(tasks=[], pairs=pairs)
    builder = _GraphBuilder(cfg, lay, g, facts, specs, scale.resolved_device())
    for env, seed in dict.fromkeys((p.env, p.seed) for p in pairs):
        builder.add_dataset(env, seed)
    for p in pairs:
        builder.add_pair(p)
    return g


def _versions() -> dict[str, str]:
    from o2o_select.experiments.bankbuild import _versions as v

    return v()


# -- plan ------------------------------------------------------------------------------------
def format_plan(cfg: ExperimentConfig, g: Graph, workers: int) -> str:
    """Per stage: what exists, what will run, its tasks, gradient and env steps, CPU-hours."""
    lines = [
        f"experiment {cfg.name}: {len(g.pairs)} pairs, "
        f"{len(_specs(cfg))} candidates each, J = {cfg.bank.iterations}",
        f"{'stage':<10} {'exist':>6} {'to run':>7} "
        f"{'grad steps':>12} {'env steps':>12} {'CPU-h':>8}",
    ]
    tot = StagePlan()
    for s in STAGES:
        sp = g.plan[s]
        lines.append(
            f"{s:<10} {sp.done:>6} {sp.todo:>7} {sp.grad_steps:>12,} {sp.env_steps:>12,} "
            f"{sp.cpu_s / 3600:>8.1f}"
        )
        tot.total += sp.total
        tot.done += sp.done
        tot.grad_steps += sp.grad_steps
        tot.env_steps += sp.env_steps
        tot.cpu_s += sp.cpu_s
    lines.append(
        f"{'total':<10} {tot.done:>6} {tot.todo:>7} {tot.grad_steps:>12,} {tot.env_steps:>12,} "
        f"{tot.cpu_s / 3600:>8.1f}"
    )
    lines.append(
        f"estimate: {tot.cpu_s / 3600:.1f} CPU-hours, "
        f"about {tot.cpu_s / 3600 / max(1, workers):.1f} h "
        f"of wall time on {workers} workers (CPU throughput measured on a 2-core machine, "
        "see o2o_select/experiments/costs.py; +-30 %)"
    )
    lines += _calibration_lines(g)
    cal = calibrated_seconds(g.plan)
    if cal is not None and tot.todo:
        lines.append(
            f"calibrated: {cal / 3600:.1f} CPU-hours, about "
            f"{cal / 3600 / max(1, workers):.1f} h of wall time on {workers} workers (each "
            "stage's estimate scaled by its measured / estimated; a stage with no timed task "
            "by all stages')"
        )
    return "\n".join(lines)


def calibrated_seconds(plan: dict[str, StagePlan]) -> float | None:
    """The remaining work's estimate, each stage's scaled by what its finished tasks took.

    ``sum_s cpu_s[s] * r[s]`` with ``r[s] = spent[s] / estimated[s]`` over the stage's
    timed tasks, or the ratio over every stage's timed tasks where a stage has none
    (``None`` when no task anywhere is timed).
    """
    timed = [sp for sp in plan.values() if sp.timed and sp.estimated_spent_s > 0]
    if not timed:
        return None
    overall = sum(sp.spent_cpu_s for sp in timed) / sum(sp.estimated_spent_s for sp in timed)
    return sum(
        sp.cpu_s
        * (
            sp.spent_cpu_s / sp.estimated_spent_s
            if sp.timed and sp.estimated_spent_s > 0
            else overall
        )
        for sp in plan.values()
    )


def _calibration_lines(g: Graph) -> list[str]:
    """The estimate against what the finished, timed tasks took (nothing if none is timed)."""
    timed = [(s, g.plan[s]) for s in STAGES if g.plan[s].timed]
    if not timed:
        return []
    spent = sum(sp.spent_cpu_s for _, sp in timed)
    est = sum(sp.estimated_spent_s for _, sp in timed)
    per = ", ".join(
        f"{s} {sp.spent_cpu_s / 3600:.2f} / {sp.estimated_spent_s / 3600:.2f} ({sp.timed} tasks)"
        for s, sp in timed
    )
    return [
        f"measured: the {sum(sp.timed for _, sp in timed)} finished tasks that recorded their "
        f"CPU time took {spent / 3600:.2f} CPU-hours, estimated {est / 3600:.2f} "
        f"(measured / estimated {spent / max(est, 1e-9):.2f}); by stage, CPU-h measured / "
        f"estimated: {per}"
    ]


# -- run ---------------------------------------------------------------------------------------
def run_experiment(
    cfg: ExperimentConfig,
    root: Path,
    pairs: list[Pair],
    scale: ScaleConfig | None = None,
    until: str | None = None,
) -> dict[str, str]:
    """Run every task the pairs still need (up to stage ``until``); returns the failures.

    Failures map a task key to its one-line error; the other tasks ran on.
    """
    root.mkdir(parents=True, exist_ok=True)
    from o2o_select.core.fsutil import atomic_write_text

    atomic_write_text(root / "config.json", json.dumps(cfg.to_dict(), indent=1) + "\n")
    g = build_graph(cfg, root, pairs, scale)
    if until is not None:
        if until not in STAGES:
            raise O2OError(f"--until {until!r}: choose from {', '.join(STAGES)}")
        g.tasks = [t for t in g.tasks if STAGES.index(t.stage) <= STAGES.index(until)]
    _log(
        f"[experiment] {len(g.tasks)} tasks to run "
        f"({', '.join(f'{s} {g.plan[s].todo}' for s in STAGES)})"
    )
    res = run_graph(g.tasks, scale, stages=STAGES)
    return res.failed


def finished_banks(cfg: ExperimentConfig, root: Path, pairs: list[Pair]) -> dict[Pair, Path]:
    """The pairs whose bank is complete and intact, with its file."""
    lay = Layout(root, cfg)
    out = {}
    for p in pairs:
        if stages.is_done(lay.bank_dir(p), bank_key(cfg, p.env, p.kind, p.seed)):
            out[p] = lay.bank_file(p)
    return out

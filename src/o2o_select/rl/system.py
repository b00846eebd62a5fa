"""d3rlpy models as a selection's candidates: the live arena built from model objects.

:func:`o2o_select.create_selection` comes here when its candidates are
``{name: d3rlpy model}``: each model is saved as its candidate's
``pretrained.d3`` in ``workdir`` and a :class:`~o2o_select.rl.live.LiveArena`
fine-tunes (``fit_online``) and evaluates them on the given env -- an id, a
factory path, an env object or a factory.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from o2o_select.core.arena import CandidateInfo
from o2o_select.core.errors import ConfigError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.rl.live import LiveArena
from o2o_select.rl.pool import CandidateSpec, CheckpointLayout, atomic_save_algo, quiet_d3rlpy
from o2o_select.rl.pool.spec import validate_spec


def model_hparams(algo: Any) -> dict[str, Any]:
    """Batch size and learning rates read from a d3rlpy model's own config."""
    cfg = algo.config
    out: dict[str, Any] = {"batch_size": cfg.batch_size}
    for f in dataclasses.fields(cfg):
        if f.name.endswith("learning_rate"):
            out[f.name] = getattr(cfg, f.name)
    if "actor_learning_rate" in out:
        out["learning_rate"] = out["actor_learning_rate"]
    return out


def d3rlpy_arena(
    models: Mapping[str, Any],
    *,
    dataset: Any,
    env: Any,
    workdir: str | Path | None,
    ledger: BudgetLedger,
    finetune_steps: int,
    eval_steps: int,
    seed: int,
    ope: Mapping[str, float] | None = None,
    behavior_value: float | None = None,
    random_value: float | None = None,
    device: str = "cpu:0",
) -> LiveArena:
    """A live arena over d3rlpy model objects.

    Parameters
    ----------
    models : mapping
        ``{name: d3rlpy algo}``, each built and (pre)trained.
    dataset : d3rlpy ReplayBuffer or path
        The offline dataset; each candidate's replay buffer starts from it.
    env : str, gymnasium.Env or callable
        See :class:`~o2o_select.rl.live.LiveArena`.
    workdir : str or Path
        Where every candidate's checkpoints go (``<name>/pretrained.d3``,
        ``ft_j.d3``...); reused as is on resume.
    ope : mapping, optional
        OPE score by name; default each model's own critic ``Q(s_0, pi(s_0))``
        on the dataset's initial states (``--ope-key critic``).

    Raises
    ------
    ConfigError
        One line: no dataset, env or workdir, a value that is no d3rlpy
        model, a bad name, or OPE scores that do not match the names.
    """
    from d3rlpy.base import LearnableBase

    from o2o_select.rl.ope import critic_estimate, initial_observations

    quiet_d3rlpy()
    for what, v in (("dataset", dataset), ("env", env), ("workdir", workdir)):
        if v is None:
            raise ConfigError(f"{what}: needed when the candidates are d3rlpy models")
    specs = []
    for name, algo in models.items():
        if not isinstance(algo, LearnableBase):
            raise ConfigError(
                f"candidates[{name!r}]: a {type(algo).__name__}, neither an OPE score "
                "nor a d3rlpy model"
            )
        spec = CandidateSpec(str(name), type(algo).__name__, {})
        validate_spec(spec, "candidates")
        specs.append(spec)
    if ope is not None:
        if set(ope) != set(models):
            raise ConfigError(f"ope: scores for {sorted(ope)}, candidates are {sorted(models)}")
        for n, v in ope.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"ope[{n!r}]: {v!r} is not a finite number")
    layout = CheckpointLayout(Path(workdir))  # type: ignore[arg-type]
    for spec in specs:
        p = layout.candidate(spec.name).policy(0)
        if not p.is_file():  # a resumed selection keeps the file it started from
            p.parent.mkdir(parents=True, exist_ok=True)
            atomic_save_algo(models[spec.name], p)
    if ope is None:
        s0 = initial_observations(dataset)
        scores = [critic_estimate(models[s.name], s0) for s in specs]
    else:
        scores = [float(ope[s.name]) for s in specs]
    arena = LiveArena(
        specs,
        dataset,
        env,
        Path(workdir),  # type: ignore[arg-type]
        finetune_steps=finetune_steps,
        eval_steps=eval_steps,
        ledger=ledger,
        seed=seed,
        ope=scores,
        behavior_value=behavior_value,
        random_value=random_value,
        device=device,
    )
    # The arena reads hyperparameters off the spec (the pool's defaults); these
    # models carry their own config, so report that.
    arena.candidates = [
        CandidateInfo(c.index, c.name, c.ope, c.algo, model_hparams(models[c.name]))
        for c in arena.candidates
    ]
    return arena

"""The public Python API: :func:`create_selection`, on the shape of optuna's ``create_study``.

A practitioner's loop::

    import o2o_select

    sel = o2o_select.create_selection(
        {"cql": 41.0, "iql": 38.5}, behavior_value=30.0, budget=40_000,
        finetune_steps=5_000, eval_steps=5_000, strategy="ours",
    )
    while not isinstance(action := sel.ask(), o2o_select.Done):
        if action.kind == "finetune":
            sel.tell(action, o2o_select.FineTuneResult(action.steps, my_finetune(action)))
        else:
            sel.tell(action, o2o_select.EvaluateResult(action.steps, my_episodes(action)))
    print(sel.result().name, sel.result().checkpoint)

This module is imported lazily by ``o2o_select`` (so ``import o2o_select``
stays light); d3rlpy candidates go through :mod:`o2o_select.rl.system`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from o2o_select.core.arena import PAPER_EVAL_STEPS, PAPER_FINETUNE_STEPS, Arena, CandidateInfo
from o2o_select.core.checks import check_positive_int, is_int
from o2o_select.core.errors import BudgetError, ConfigError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.selection import Selection, Tracker, check_storage
from o2o_select.core.strategies import STRATEGIES, Problem, Strategy, make_strategy

#: Format of a selection's storage header (a :class:`~o2o_select.core.journal.Journal`).
STORAGE_FORMAT = "o2o-selection/1"


def _is_score(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _named_scores(candidates: Any) -> list[CandidateInfo] | None:
    """``candidates`` as names + OPE scores, or ``None`` when they are models."""
    if isinstance(candidates, Mapping):
        items: list[Any] = list(candidates.items())
    elif isinstance(candidates, Sequence) and not isinstance(candidates, str):
        items = list(candidates)
    else:
        raise ConfigError(
            "candidates must be a mapping name -> OPE score (or name -> d3rlpy model), "
            f"or a list of (name, score) pairs; got {type(candidates).__name__}"
        )
    if not items:
        raise ConfigError("candidates: give at least one candidate")
    given: list[CandidateInfo] = [c for c in items if isinstance(c, CandidateInfo)]
    if len(given) == len(items):
        pairs: list[tuple[Any, Any]] = [(c.name, c.ope) for c in given]
    else:
        pairs = []
        for k, c in enumerate(items):
            if not (isinstance(c, tuple) and len(c) == 2):
                raise ConfigError(f"candidates[{k}]: expected a (name, score) pair, got {c!r}")
            pairs.append(c)
        if isinstance(candidates, Mapping) and not all(_is_score(v) for _, v in pairs):
            for name, v in pairs:
                if not _is_score(v) and not hasattr(v, "fit_online"):
                    raise ConfigError(
                        f"candidates[{name!r}]: a {type(v).__name__}, neither an OPE score "
                        "nor a d3rlpy model"
                    )
            return None  # name -> d3rlpy model
    seen: set[str] = set()
    for k, (name, score) in enumerate(pairs):
        if not isinstance(name, str) or not name or len(name) > 100:
            raise ConfigError(f"candidates[{k}]: name {name!r} is not a non-empty string")
        if name in seen:
            raise ConfigError(f"candidates: name {name!r} appears twice")
        seen.add(name)
        if not _is_score(score) or not math.isfinite(score):
            raise ConfigError(f"candidates[{name!r}]: OPE score {score!r} is not a finite number")
    if given:
        return [
            CandidateInfo(k, c.name, float(c.ope), c.algo, dict(c.hparams), c.probe_actions)
            for k, c in enumerate(given)
        ]
    return [CandidateInfo(k, name, float(score)) for k, (name, score) in enumerate(pairs)]


def _strategy(strategy: str | Strategy, config: Any) -> tuple[Strategy, str]:
    if isinstance(strategy, Strategy):
        if config is not None:
            raise ConfigError("give config= with a strategy name, not with a strategy object")
        return strategy, strategy.name
    if not isinstance(strategy, str):
        raise ConfigError(f"strategy must be a name or a Strategy, got {type(strategy).__name__}")
    name = strategy.lower()
    if name not in STRATEGIES:
        raise ConfigError(f"unknown strategy {strategy!r}; choose from {', '.join(STRATEGIES)}")
    cls = STRATEGIES[name]
    if config is not None and (
        cls.config_class is None or not isinstance(config, cls.config_class)
    ):
        want = "none" if cls.config_class is None else cls.config_class.__name__
        raise ConfigError(
            f"strategy {strategy!r} takes config of type {want}, got {type(config).__name__}"
        )
    made = make_strategy(name) if config is None else make_strategy(name, config=config)
    return made, name


def _tracker(tracker: str | Tracker | None, tracker_dir: str | Path | None, label: str) -> Any:
    if tracker is None or not isinstance(tracker, str):
        return tracker
    from o2o_select.tracking import make_tracker

    return make_tracker(tracker, tracker_dir, run_name=label)


def create_selection(
    candidates: Any,
    behavior_value: float | None,
    budget: int,
    finetune_steps: int = PAPER_FINETUNE_STEPS,
    eval_steps: int = PAPER_EVAL_STEPS,
    strategy: str | Strategy = "recommended",
    storage: str | Path | None = None,
    seed: int = 0,
    *,
    config: Any = None,
    tracker: str | Tracker | None = None,
    tracker_dir: str | Path | None = None,
    random_value: float | None = None,
    dataset: Any = None,
    env: Any = None,
    workdir: str | Path | None = None,
    ope: Mapping[str, float] | None = None,
    device: str = "cpu:0",
) -> Selection:
    """Start (or, with an existing ``storage``, resume) an online policy selection.

    Parameters
    ----------
    candidates : mapping or sequence
        The pretrained candidates: ``{name: OPE score}`` or ``[(name, score), ...]``
        (trained and scored elsewhere; any score whose order ranks them), a list
        of :class:`~o2o_select.core.arena.CandidateInfo`, or ``{name: d3rlpy
        model}`` -- then ``dataset``, ``env`` and ``workdir`` are needed and the
        selection runs them itself (:meth:`Selection.optimize`).
    behavior_value : float or None
        ``v_B``, the behaviour policy's mean return (the dataset's mean episode
        return); ``None`` only with d3rlpy models (then computed from ``dataset``).
    budget : int
        ``N``, the hard limit on online transitions.
    finetune_steps, eval_steps : int
        Transitions per fine-tuning iteration and per evaluation (the paper's
        10K + 10K by default).
    strategy : str or Strategy
        A registry name (``"recommended"``, ``"ours"``, ``"oe"``, ...: ``o2o run
        --help`` lists them) or a strategy object.
    storage : str or Path, optional
        A journal file: every charge and result is appended as it happens, and
        a selection created again with the same arguments and storage resumes
        where it stopped (a storage written by another selection is refused).
    seed : int
        The strategy's own randomness (forecast simulations) and, with d3rlpy
        models, the fine-tuning and evaluation seeds.
    config : dataclass, optional
        The strategy's settings (e.g. ``OursConfig(...)``).
    tracker : {"tensorboard", "mlflow"} or Tracker, optional
        Log each online step's estimate, forecast bound (UCB), budget spent and
        switch (see :mod:`o2o_select.tracking`).
    tracker_dir : str or Path, optional
        TensorBoard's log dir (default ``runs/``) or MLflow's file store
        (default ``mlruns/``).
    random_value : float, optional
        A uniform-random policy's mean return, for strategies that use it.
    dataset, env, workdir, ope, device
        With d3rlpy models only: the offline dataset (a d3rlpy ``ReplayBuffer``
        or its dump), the gymnasium env (id, factory path, env object or
        factory), the folder that keeps every fine-tuned checkpoint, optional
        OPE scores by name (default: each model's own critic,
        ``Q(s_0, pi(s_0))``) and the torch device.

    Returns
    -------
    Selection
        ``ask()`` / ``tell(action, result)`` / ``result()``; ``optimize(system)``.

    Raises
    ------
    O2OError
        One line naming the argument: bad candidates, a budget below the
        strategy's minimum, a storage written by another selection, ...
    """
    infos = _named_scores(candidates)
    for what, v in (("finetune_steps", finetune_steps), ("eval_steps", eval_steps)):
        check_positive_int(v, what, error=ConfigError)
    if not is_int(budget, 0):
        raise BudgetError(f"budget must be a non-negative integer, got {budget!r}")
    if not is_int(seed, 0):
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    strat, label = _strategy(strategy, config)
    ledger = BudgetLedger(budget)
    system: Arena | None = None
    if infos is None:
        from o2o_select.rl.system import d3rlpy_arena

        system = d3rlpy_arena(
            candidates,
            dataset=dataset,
            env=env,
            workdir=workdir,
            ledger=ledger,
            finetune_steps=finetune_steps,
            eval_steps=eval_steps,
            seed=seed,
            ope=ope,
            behavior_value=behavior_value,
            random_value=random_value,
            device=device,
        )
        infos = list(system.candidates)
        vb = system.behavior_value
    else:
        extra = [n for n, v in (("dataset", dataset), ("env", env), ("workdir", workdir)) if v]
        if extra or ope is not None:
            raise ConfigError(
                f"{', '.join(extra or ['ope'])}: only for d3rlpy models; these candidates "
                "are names with OPE scores"
            )
        if not _is_score(behavior_value) or not math.isfinite(float(behavior_value or 0)):
            raise ConfigError(f"behavior_value {behavior_value!r} is not a finite number")
        vb = float(behavior_value)  # type: ignore[arg-type]
    why = type(strat).budget_shortfall(budget, finetune_steps, eval_steps, len(infos), label=label)
    if why is not None:
        raise BudgetError(why)
    if "probe_actions" in strat.needs and any(c.probe_actions is None for c in infos):
        raise ConfigError(
            f"strategy {label!r} needs probe_actions (greedy actions on dataset states) "
            "for every candidate; give CandidateInfo(..., probe_actions=...)"
        )
    if strat.needs_oracle:
        raise ConfigError(f"strategy {label!r} needs true values, which only a curve bank has")
    problem = Problem(
        candidates=infos,
        behavior_value=vb,
        finetune_steps=finetune_steps,
        eval_steps=eval_steps,
        budget=budget,
        random_value=None if random_value is None else float(random_value),
    )
    journal = None
    if storage is not None:
        from o2o_select.core.journal import Journal

        header = {
            "selection": STORAGE_FORMAT,
            "strategy": label,
            "budget": budget,
            "finetune_steps": finetune_steps,
            "eval_steps": eval_steps,
            "behavior_value": vb,
            "candidates": [[c.name, c.ope] for c in infos],
            "seed": seed,
            "config": repr(config if config is not None else getattr(strat, "config", None)),
        }
        check_storage(storage, header)
        journal = Journal(storage, header, n_candidates=len(infos))
    sel = Selection(
        strat,
        problem,
        ledger,
        seed=seed,
        journal=journal,
        tracker=_tracker(tracker, tracker_dir, label),
        owns=True,
        system=system,
    )
    return sel

"""A scripted arena: every answer written in advance, no environment, no randomness."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from o2o_select.core.arena import Arena, CandidateInfo, Evaluation
from o2o_select.core.errors import O2OError
from o2o_select.core.ledger import BudgetLedger


class ScriptedArena(Arena):
    """An :class:`~o2o_select.core.arena.Arena` whose evaluations return scripted values.

    Evaluating ``pi^i_j`` returns ``values[i][j]`` (also the oracle's
    :meth:`true_value`), so a strategy's decisions on it are a pure function
    of the script, its settings and its seed: what strategy tests and the
    contract suite (:mod:`o2o_select.testing.contract`) need.

    Parameters
    ----------
    values : array_like
        ``values[i][j]``: the value of candidate ``i`` after ``j`` fine-tuning
        iterations (``K`` rows, one column per checkpoint, ``j = 0`` the
        pretrained policy).
    ope : array_like
        The candidates' OPE estimates (``K`` of them).
    budget : int
        The ledger's limit, in transitions.
    behavior_value : float
        The dataset's mean return ``v_B``.
    finetune_steps, eval_steps : int
        Transitions per fine-tuning iteration and per default evaluation.
    train : mapping, optional
        ``(i, j) -> returns`` of the exploration episodes completed by the
        iteration that made ``pi^i_j`` (none where absent); :attr:`train` can
        also be filled after construction.
    episodes : int
        ``n_episodes`` of every evaluation.
    sd : array_like, optional
        ``sd[i][j]``: the evaluation's reported standard deviation (``None``
        when not given).
    random_value : float, optional
        A uniform-random policy's mean return (``None``: unknown).
    probe_actions : array_like, optional
        Each candidate's probe actions (strategies that need them, A-OPS).

    Attributes
    ----------
    calls : list of (str, int)
        ``("finetune", i)`` / ``("evaluate", i)`` for every hook call, in order
        (work answered from a journal on resume does not appear).

    Raises
    ------
    O2OError
        If ``values`` is not a ``K`` x ``J`` table of finite numbers with
        ``J >= 1``, or ``ope``, ``sd`` or ``probe_actions`` do not match it;
        when a strategy evaluates a checkpoint past the script's last column.
    """

    has_oracle = True

    def __init__(
        self,
        values: ArrayLike,
        ope: ArrayLike,
        budget: int,
        behavior_value: float = 0.0,
        finetune_steps: int = 10,
        eval_steps: int = 10,
        *,
        train: Mapping[tuple[int, int], Sequence[float]] | None = None,
        episodes: int = 1,
        sd: ArrayLike | None = None,
        random_value: float | None = None,
        probe_actions: ArrayLike | None = None,
    ) -> None:
        table = np.asarray(values, dtype=float)
        if table.ndim != 2 or table.shape[1] < 1 or not np.isfinite(table).all():
            raise O2OError(
                f"values must be a K x J table of finite numbers, got shape {table.shape}"
            )
        scores = np.asarray(ope, dtype=float)
        if scores.shape != table.shape[:1]:
            raise O2OError(f"ope has shape {scores.shape} for {table.shape[0]} candidates")
        spread = None if sd is None else np.asarray(sd, dtype=float)
        if spread is not None and spread.shape != table.shape:
            raise O2OError(f"sd has shape {spread.shape}, values {table.shape}")
        probes = None if probe_actions is None else np.asarray(probe_actions, dtype=float)
        if probes is not None and (probes.ndim != 2 or len(probes) != table.shape[0]):
            raise O2OError(f"probe_actions has shape {probes.shape}, values {table.shape}")
        cands = [
            CandidateInfo(
                i,
                f"c{i}",
                float(o),
                probe_actions=None if probes is None else tuple(float(x) for x in probes[i]),
            )
            for i, o in enumerate(scores)
        ]
        super().__init__(cands, behavior_value, finetune_steps, eval_steps, BudgetLedger(budget))
        self.values = table
        self.sd = spread
        self.episodes = int(episodes)
        self.random_value = None if random_value is None else float(random_value)
        self.calls: list[tuple[str, int]] = []
        #: (i, j) -> exploration returns of the iteration that produced pi^i_j
        self.train: dict[tuple[int, int], tuple[float, ...]] = {
            k: tuple(float(x) for x in v) for k, v in (train or {}).items()
        }

    def _cell(self, i: int, j: int) -> tuple[int, int]:
        if j >= self.values.shape[1]:
            raise O2OError(
                f"ScriptedArena: candidate {i} checkpoint {j} is past the script's "
                f"{self.values.shape[1]} columns; script more checkpoints"
            )
        return i, j

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        """The scripted exploration returns of the iteration that made ``pi^i_j``."""
        return self.train.get((i, j), ())

    def true_value(self, i: int, j: int) -> float:
        """``values[i][j]``."""
        return float(self.values[self._cell(i, j)])

    def perform_finetune(self, i: int) -> None:
        """Record the call; nothing else happens."""
        self.calls.append(("finetune", i))

    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        """``values[i][j]`` over :attr:`episodes` episodes (``sd[i][j]`` where scripted)."""
        self.calls.append(("evaluate", i))
        cell = self._cell(i, j)
        sd = None if self.sd is None else float(self.sd[cell])
        return Evaluation(i, j, float(self.values[cell]), self.episodes, steps, sd)


__all__ = ["ScriptedArena"]

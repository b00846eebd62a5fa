"""The world a strategy acts on: a recorded curve bank or live candidates.

An :class:`Arena` owns the candidates and the :class:`~o2o_select.core.ledger.BudgetLedger`.
Its two online operations -- fine-tune one iteration, evaluate for ``steps``
transitions -- charge the ledger *first* and only then do the work, so no code
path can spend more than the budget.  Subclasses implement the two public,
typed hooks :meth:`Arena.perform_finetune` and :meth:`Arena.perform_evaluate`
(which returns an :class:`Evaluation`): :class:`o2o_select.core.bank.BankArena`
replays a curve bank, the RL backend's live arena runs d3rlpy, and a user's own
system can be one more subclass.  A :class:`~o2o_select.core.selection.Selection`
charges when it asks and then calls :meth:`Arena.finetune_paid` /
:meth:`Arena.evaluate_paid`, which do the work without charging again.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from o2o_select.core.errors import O2OError, OracleUnavailableError
from o2o_select.core.ledger import BudgetLedger

#: The paper's online iteration: 10K transitions of fine-tuning, then 10K of evaluation.
PAPER_FINETUNE_STEPS = 10_000
PAPER_EVAL_STEPS = 10_000


@dataclass(frozen=True)
class CandidateInfo:
    """What a strategy may know about a pretrained candidate before going online."""

    index: int
    name: str
    ope: float
    algo: str = ""
    hparams: dict[str, Any] = field(default_factory=dict)
    #: The pretrained policy's greedy actions on a fixed sample of dataset
    #: states, flattened (a bank's ``probe_actions``); ``None`` where unknown.
    probe_actions: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Evaluation:
    """Result of one online evaluation of ``pi^i_j``.

    ``estimate`` is the mean return of the episodes used; ``n_episodes`` how
    many; ``sd`` their standard deviation when the arena reports it (so the
    estimate's standard error is ``sd / sqrt(n_episodes)``).
    """

    candidate: int
    checkpoint: int
    estimate: float
    n_episodes: int
    steps: int
    sd: float | None = None


@dataclass(frozen=True)
class FineTuned:
    """Outcome of one fine-tuning iteration: the candidate's new checkpoint index.

    ``train_returns``: returns of the exploration episodes completed during
    the iteration (free information; empty where the arena has none).
    """

    candidate: int
    checkpoint: int
    train_returns: tuple[float, ...] = ()


class Arena(ABC):
    """Candidates plus a ledger; the only door to online interaction.

    What :func:`~o2o_select.core.strategies.problem_for` reads of an arena is
    declared here: :attr:`candidates`, :attr:`behavior_value`,
    :attr:`finetune_steps`, :attr:`eval_steps`, the ledger's limit,
    :attr:`has_oracle` (then :meth:`true_value`) and :attr:`random_value`.

    Attributes
    ----------
    has_oracle : bool
        Whether :meth:`true_value` knows ``v^i_j`` (recorded curve banks).
    random_value : float or None
        A uniform-random policy's mean return where the arena knows it.
    """

    has_oracle: ClassVar[bool] = False

    def __init__(
        self,
        candidates: Sequence[CandidateInfo],
        behavior_value: float,
        finetune_steps: int,
        eval_steps: int,
        ledger: BudgetLedger,
    ) -> None:
        if not candidates:
            raise O2OError("an arena needs at least one candidate")
        self.candidates = list(candidates)
        self.behavior_value = float(behavior_value)
        self.finetune_steps = int(finetune_steps)
        self.eval_steps = int(eval_steps)
        self.ledger = ledger
        self.random_value: float | None = None
        self._checkpoint = [0] * len(self.candidates)

    # -- state --------------------------------------------------------------
    @property
    def n_candidates(self) -> int:
        """``K``, the number of candidates."""
        return len(self.candidates)

    def checkpoint(self, i: int) -> int:
        """How many fine-tuning iterations candidate ``i`` has had."""
        return self._checkpoint[i]

    # -- online operations (charged) ----------------------------------------
    def finetune(self, i: int) -> int:
        """Fine-tune candidate ``i`` for one iteration; return its new checkpoint index.

        Charges ``finetune_steps`` first; a refused charge runs nothing.
        """
        c = self.candidates[i]
        self.ledger.charge("finetune", self.finetune_steps, c.name, self._checkpoint[i] + 1)
        return self.finetune_paid(i).checkpoint

    def evaluate(self, i: int, steps: int | None = None) -> Evaluation:
        """Evaluate candidate ``i`` at its current checkpoint for ``steps`` transitions.

        Charges ``steps`` (default ``eval_steps``) first; a refused charge runs nothing.
        """
        steps = self.eval_steps if steps is None else int(steps)
        self.ledger.charge("evaluate", steps, self.candidates[i].name, self._checkpoint[i])
        return self.evaluate_paid(i, steps)

    def finetune_paid(self, i: int) -> FineTuned:
        """One fine-tuning iteration of candidate ``i`` whose charge the caller already made.

        Only a :class:`~o2o_select.core.selection.Selection` (which charges at
        ``ask``) and :meth:`finetune` call it.
        """
        self.perform_finetune(i)
        self._checkpoint[i] += 1
        j = self._checkpoint[i]
        return FineTuned(i, j, self.train_returns(i, j))

    def evaluate_paid(self, i: int, steps: int) -> Evaluation:
        """An evaluation of candidate ``i`` whose ``steps`` the caller already charged.

        Raises
        ------
        O2OError
            If the hook's :class:`Evaluation` is for another policy or step count.
        """
        j = self._checkpoint[i]
        out = self.perform_evaluate(i, j, steps)
        if (out.candidate, out.checkpoint, out.steps) != (i, j, steps):
            raise O2OError(
                f"{type(self).__name__}.perform_evaluate returned an evaluation of candidate "
                f"{out.candidate} checkpoint {out.checkpoint} for {out.steps} transitions; "
                f"asked candidate {i} checkpoint {j} for {steps}"
            )
        return out

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        """Returns of the exploration episodes completed while fine-tuning ``pi^i_j``.

        They cost no extra budget (they are the fine-tuning rollouts); arenas
        that do not record them return ``()``.
        """
        return ()

    def replay_finetune(self, i: int, checkpoint: int) -> None:
        """Put candidate ``i`` at ``checkpoint`` without running or charging (resume)."""
        self._checkpoint[i] = checkpoint
        self._restored(i, checkpoint)

    def replay_evaluate(self, i: int, j: int, steps: int) -> None:  # noqa: B027 - optional hook
        """Resume hook: an evaluation of ``pi^i_j`` was answered from the journal.

        Arenas that derive evaluation seeds from how often a policy was
        evaluated count it here, so a resumed run draws what an uninterrupted
        one would.
        """

    def _restored(self, i: int, j: int) -> None:  # noqa: B027 - optional hook
        """Hook: candidate ``i`` now stands at checkpoint ``j`` (live arenas reload it)."""

    # -- oracle (banks only) --------------------------------------------------
    def true_value(self, i: int, j: int) -> float:
        """True value ``v^i_j``; only recorded curve banks know it."""
        raise OracleUnavailableError(
            "true values are unknown for live candidates; the 'best' strategy needs a curve bank"
        )

    # -- hooks ----------------------------------------------------------------
    @abstractmethod
    def perform_finetune(self, i: int) -> None:
        """Run one fine-tuning iteration of candidate ``i`` (already charged).

        Candidate ``i`` stands at checkpoint ``self.checkpoint(i)``; the
        iteration makes checkpoint ``self.checkpoint(i) + 1`` (the base class
        moves the counter once the hook returns).
        """

    @abstractmethod
    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        """Evaluate ``pi^i_j`` for ``steps`` transitions (already charged).

        Returns
        -------
        Evaluation
            For candidate ``i``, checkpoint ``j`` and ``steps`` transitions.
        """

"""The strategy interface: ask/tell, driven by events.

A strategy never touches an environment.  The driver (:func:`run_strategy`)
asks it for the next :class:`Action`, performs that action on an
:class:`~o2o_select.core.arena.Arena` (which charges the ledger first), and
tells the strategy the outcome.  The same strategy object therefore runs
against a recorded curve bank and against live d3rlpy candidates, the way Ray
Tune's schedulers and optuna's pruners are driven by trial events.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from o2o_select.core.arena import Arena, CandidateInfo, Evaluation
from o2o_select.core.arena import FineTuned as FineTuned  # re-exported: strategies import it here
from o2o_select.core.errors import BudgetError, O2OError
from o2o_select.core.strategies.records import HistoryStep, step_from_dict

if TYPE_CHECKING:
    from o2o_select.core.journal import Journal
    from o2o_select.core.selection import Tracker


@dataclass(frozen=True)
class FineTune:
    """Fine-tune ``candidate`` for one iteration (costs ``finetune_steps``)."""

    candidate: int


@dataclass(frozen=True)
class Evaluate:
    """Evaluate ``candidate`` at its current checkpoint for ``steps`` transitions.

    ``steps=None`` means the arena's default ``eval_steps``.
    """

    candidate: int
    steps: int | None = None


Action = FineTune | Evaluate


#: The outcome of :class:`FineTune` is a :class:`~o2o_select.core.arena.FineTuned`
#: (defined beside :class:`~o2o_select.core.arena.Evaluation`, what arenas return).
Outcome = FineTuned | Evaluation


@dataclass(frozen=True)
class Problem:
    """What a strategy knows when the online stage starts."""

    candidates: Sequence[CandidateInfo]
    behavior_value: float
    finetune_steps: int
    eval_steps: int
    budget: int
    #: ``true_value(i, j)`` where the arena has an oracle (curve banks), else ``None``.
    true_value: Callable[[int, int], float] | None = None
    #: Mean return of a uniform-random policy, where the arena knows it.
    random_value: float | None = None

    @property
    def n_candidates(self) -> int:
        """``K``, the number of candidates."""
        return len(self.candidates)


@dataclass
class SelectionResult:
    """What a strategy returns: the selected policy and how it got there."""

    strategy: str
    candidate: int
    name: str
    checkpoint: int
    estimate: float | None
    spent: int
    budget: int
    history: list[HistoryStep] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The fields, each history record as ``step_to_dict`` gives it."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["history"] = [h.to_dict() for h in self.history]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SelectionResult:
        """The result :meth:`to_dict` wrote (the history through :func:`step_from_dict`).

        Raises
        ------
        O2OError
            If a key is missing or unknown, or a history record matches no record class.
        """
        names = [f.name for f in fields(cls)]
        if not isinstance(d, dict) or set(d) != set(names):
            got = sorted(d) if isinstance(d, dict) else type(d).__name__
            raise O2OError(f"a selection result has the keys {names}, got {got}")
        kw = dict(d)
        kw["history"] = [step_from_dict(h) for h in d["history"]]
        return cls(**kw)


class Strategy(ABC):
    """One online selection strategy.

    Life cycle: :meth:`start` once, then alternate :meth:`ask` / :meth:`tell`
    until :meth:`ask` returns ``None``, then :meth:`recommend`.
    """

    #: Registry name (``--strategies ours``).
    name: ClassVar[str]
    #: Whether the strategy needs ``Problem.true_value`` (oracle).
    needs_oracle: ClassVar[bool] = False
    #: What else it needs to know of the candidates (``"probe_actions"``).
    needs: ClassVar[tuple[str, ...]] = ()
    #: Whether its config is built from a run's forecast settings (Algorithm 1's constants:
    #: pseudo-observations, model, simulations, quantile), given as ``config=OursConfig(...)``.
    takes_forecast_config: ClassVar[bool] = False
    #: The frozen dataclass of its own settings (``config=...``; a run's ``[strategy.NAME]``
    #: table), or ``None`` for a strategy without any.
    config_class: ClassVar[type | None] = None

    def __init__(self) -> None:
        self.problem: Problem | None = None
        self.rng: np.random.Generator = np.random.default_rng(0)
        self.history: list[HistoryStep] = []

    def start(self, problem: Problem, rng: np.random.Generator) -> None:
        """Reset all state for a new online stage.

        Raises
        ------
        O2OError
            If the strategy needs an oracle and ``problem`` has none.
        BudgetError
            If ``problem.budget`` is below :meth:`minimum_budget` (one line, from
            :meth:`budget_shortfall`), before anything is asked or spent.
        """
        if self.needs_oracle and problem.true_value is None:
            raise O2OError(f"strategy {self.name!r} needs true values, which only a curve bank has")
        short = self.budget_shortfall(
            problem.budget, problem.finetune_steps, problem.eval_steps, problem.n_candidates
        )
        if short is not None:
            raise BudgetError(short)
        self.problem = problem
        self.rng = rng
        self.history = []
        self._start()

    @abstractmethod
    def _start(self) -> None: ...

    @abstractmethod
    def ask(self, remaining: int) -> Action | None:
        """The next action, or ``None`` when done; ``remaining`` is the ledger's budget left."""

    def tell(self, action: Action, outcome: Outcome) -> None:  # noqa: B027 - optional hook
        """Receive the outcome of the last action."""

    @classmethod
    def minimum_budget(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> int:
        """The smallest budget this strategy can use (0: any budget, even none).

        A subclass that needs some online work to make any decision declares
        what that work costs here; :meth:`start` refuses a smaller budget, and
        the contract suite (:mod:`o2o_select.testing`) checks both the refusal
        and that the minimum itself is enough to run.
        """
        return 0

    @classmethod
    def budget_shortfall(
        cls,
        budget: int,
        finetune_steps: int,
        eval_steps: int,
        n_candidates: int,
        label: str | None = None,
    ) -> str | None:
        """Why ``budget`` is below :meth:`minimum_budget`, or ``None`` when it is not.

        The reason is one line naming the strategy (as ``label``, e.g. the
        alias or variant the user gave).
        """
        need = cls.minimum_budget(finetune_steps, eval_steps, n_candidates)
        if budget >= need:
            return None
        who = cls.name if label in (None, cls.name) else f"{label} ({cls.name})"
        why = cls._minimum_reason(finetune_steps, eval_steps, n_candidates)
        return f"strategy {who!r}: budget {budget} is below its minimum {need}{why}"

    @classmethod
    def _minimum_reason(cls, finetune_steps: int, eval_steps: int, n_candidates: int) -> str:
        return ""

    def describe(self) -> dict[str, Any] | None:
        """What the strategy decided before acting, for reports (``None``: nothing to say)."""
        return None

    @abstractmethod
    def recommend(self) -> tuple[int, int, float | None]:
        """``(candidate, checkpoint, estimate)`` of the policy to deploy."""

    # -- helpers ---------------------------------------------------------------
    @property
    def p(self) -> Problem:
        """The :class:`Problem` of the online stage; refuses use before :meth:`start`."""
        if self.problem is None:
            raise RuntimeError("strategy used before start()")
        return self.problem

    def ope_order(self) -> list[int]:
        """Candidate indices by decreasing OPE estimate (ties: lower index first)."""
        return sorted(range(self.p.n_candidates), key=lambda i: (-self.p.candidates[i].ope, i))

    def ope_ranks(self) -> list[int]:
        """``r^i``: 1 for the best OPE estimate, K for the worst."""
        ranks = [0] * self.p.n_candidates
        for r, i in enumerate(self.ope_order(), start=1):
            ranks[i] = r
        return ranks


def deployments(history: Sequence[HistoryStep]) -> int:
    """How many times a different policy went online.

    The paper's "deployment complexity" direction: each run of consecutive
    iterations on one candidate is one deployment.
    """
    count, last = 0, None
    for h in history:
        if h.candidate != last:
            count += 1
        last = h.candidate
    return count


def problem_for(arena: Arena) -> Problem:
    """The :class:`Problem` a strategy sees for ``arena``.

    It reads only what :class:`~o2o_select.core.arena.Arena` declares: the
    candidates, ``behavior_value``, the step sizes, the ledger's limit,
    ``random_value`` and, where ``has_oracle``, ``true_value``.
    """
    return Problem(
        candidates=arena.candidates,
        behavior_value=arena.behavior_value,
        finetune_steps=arena.finetune_steps,
        eval_steps=arena.eval_steps,
        budget=arena.ledger.limit,
        true_value=arena.true_value if arena.has_oracle else None,
        random_value=arena.random_value,
    )


def run_strategy(
    strategy: Strategy,
    arena: Arena,
    seed: int | np.random.Generator = 0,
    on_event: Callable[[Action, Outcome], None] | None = None,
    journal: Journal | None = None,
    tracker: Tracker | None = None,
) -> SelectionResult:
    """Drive ``strategy`` on ``arena`` until it stops; return its selection.

    One loop: a :class:`~o2o_select.core.selection.Selection` over the
    arena's ledger asks (charging the ledger before anything runs, so the
    budget cannot be exceeded whatever the strategy asks; a strategy asking
    for more than is left is a bug and surfaces as
    :class:`~o2o_select.core.errors.BudgetExceededError`), the arena does the
    paid-for work, and the selection is told its outcome.

    With a :class:`~o2o_select.core.journal.Journal`, every charge and outcome
    is logged as it happens, and a journal from an interrupted run is
    replayed first (see :mod:`o2o_select.core.journal`); the replayed steps
    reach ``on_event`` too, before the new ones.  A ``tracker``
    (:mod:`o2o_select.tracking`) gets each new step; the caller closes it.
    """
    from o2o_select.core.selection import Selection

    sel = Selection(
        strategy,
        problem_for(arena),
        arena.ledger,
        seed=seed,
        journal=journal,
        tracker=tracker,
        system=arena,
    )
    if on_event is not None:
        for action, outcome in sel.replayed:
            on_event(action, outcome)
    return sel.optimize(arena, on_event=on_event)

"""A selection driven by ask/tell: the one loop behind the API, live runs and replay.

A :class:`Selection` owns what an online stage needs besides the work itself:
the :class:`~o2o_select.core.ledger.BudgetLedger`, the strategy and its
history, and (optionally) a :class:`~o2o_select.core.journal.Journal` and a
:class:`Tracker`.  It has the shape of optuna's ``Study``: :meth:`Selection.ask`
gives the next action, the caller does it -- on a curve bank, on live d3rlpy
candidates, or on its own system -- and :meth:`Selection.tell` hands back the
result; :meth:`Selection.optimize` is that loop over an
:class:`~o2o_select.core.arena.Arena` or a callable.

The budget is charged when an action is *asked*, before anything runs, so no
told result can make a selection overspend; a bad tell is refused in one line
and changes nothing (the action stays asked and can be told again).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from o2o_select.core.arena import Arena, Evaluation, FineTuned
from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies.base import (
    Action,
    FineTune,
    Outcome,
    Problem,
    SelectionResult,
    Strategy,
)
from o2o_select.core.strategies.records import HistoryStep, OursStep

if TYPE_CHECKING:
    from o2o_select.core.journal import Journal


class SelectionError(O2OError):
    """A selection was told something it did not ask, or used out of turn."""


# -- what ask() returns ---------------------------------------------------------------------
@dataclass(frozen=True)
class AskedWork:
    """Online work a selection asked for, already charged to its budget.

    Attributes
    ----------
    seq : int
        The step's number in the selection (0, 1, ...); :meth:`Selection.tell`
        checks that the told action is the asked one.
    candidate : int
        The candidate's index.
    name : str
        The candidate's name.
    checkpoint : int
        For a fine-tuning iteration the checkpoint it makes (the candidate stood
        at ``checkpoint - 1``); for an evaluation the checkpoint evaluated
        (0: the pretrained policy).
    steps : int
        Online transitions to spend on it (charged at ask).
    """

    kind: ClassVar[str]
    seq: int
    candidate: int
    name: str
    checkpoint: int
    steps: int


@dataclass(frozen=True)
class FineTuneAction(AskedWork):
    """Fine-tune candidate ``candidate`` for ``steps`` transitions, making ``checkpoint``."""

    kind: ClassVar[str] = "finetune"


@dataclass(frozen=True)
class EvaluateAction(AskedWork):
    """Evaluate candidate ``candidate``'s checkpoint ``checkpoint`` for ``steps`` transitions."""

    kind: ClassVar[str] = "evaluate"


@dataclass(frozen=True, eq=False)
class Done:
    """The strategy stopped; ``result`` is the policy it selects."""

    kind: ClassVar[str] = "done"
    result: SelectionResult


Asked = FineTuneAction | EvaluateAction | Done


# -- what tell() takes ----------------------------------------------------------------------
@dataclass(frozen=True)
class WorkResult:
    """What the caller's system reports for asked work.

    Attributes
    ----------
    steps : int
        Online transitions the work made; must equal the asked ``steps``.
    """

    steps: int


@dataclass(frozen=True)
class FineTuneResult(WorkResult):
    """A fine-tuning iteration's report: ``steps`` and the exploration episodes' returns.

    ``train_returns`` (possibly empty) are free information some strategies use.
    """

    train_returns: Sequence[float] = ()


@dataclass(frozen=True)
class EvaluateResult(WorkResult):
    """An evaluation's report: ``steps`` and the return of every episode it completed.

    At least one return; their mean is the estimate and their (population)
    standard deviation the ``sd``, as the arenas compute them.
    """

    returns: Sequence[float]


Told = FineTuneResult | EvaluateResult | FineTuned | Evaluation


# -- tracking -------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepLog:
    """What a :class:`Tracker` gets after each online step.

    Attributes
    ----------
    seq : int
        The step's number.
    kind : str
        ``"finetune"`` or ``"evaluate"``.
    candidate : str
        The candidate's name; ``index`` its index and ``checkpoint`` its
        checkpoint after the step.
    steps : int
        Transitions the step cost.
    spent, budget : int
        Budget spent after the step, and the limit.
    estimate : float or None
        The step's value estimate: the evaluation's mean return, or the mean
        of the exploration episodes of a fine-tuning iteration (``None``
        where it had none).
    ucb : float or None
        The strategy's forecast upper bound for the candidate after the step
        (Algorithm 1's ``max_ucb``), where it keeps one.
    switch : bool
        Whether the step went to another candidate than the one before (a
        new deployment).
    """

    seq: int
    kind: str
    candidate: str
    index: int
    checkpoint: int
    steps: int
    spent: int
    budget: int
    estimate: float | None
    ucb: float | None
    switch: bool


class Tracker(Protocol):
    """Where a selection's steps are logged (TensorBoard, MLflow: :mod:`o2o_select.tracking`)."""

    def log_step(self, step: StepLog) -> None:
        """Log one online step."""

    def log_result(self, result: SelectionResult) -> None:
        """Log the selection's outcome once it is done."""

    def close(self) -> None:
        """Flush and close."""


# -- the selection --------------------------------------------------------------------------
@dataclass
class _Pending:
    asked: FineTuneAction | EvaluateAction
    action: Action


@dataclass
class Selection:
    """One online selection: strategy, ledger, history, journal, driven by ask/tell.

    Make one with :func:`o2o_select.create_selection`; this constructor is
    the core's (a strategy object and a :class:`Problem`).

    Parameters
    ----------
    strategy : Strategy
        The strategy; :meth:`Strategy.start` is called here.
    problem : Problem
        What the strategy knows before going online.
    ledger : BudgetLedger, optional
        The hard limit (``problem.budget`` transitions when not given).
    seed : int or numpy.random.Generator
        The strategy's own randomness (forecast simulations).
    journal : Journal, optional
        Every charge and outcome is appended as it happens; a journal with
        recorded steps is replayed here first (the strategy re-asks, the
        journal answers, nothing is charged), so the selection resumes where
        it stopped.  :attr:`replayed` lists the replayed steps.
    tracker : Tracker, optional
        Gets a :class:`StepLog` after each new (not replayed) step.
    owns : bool
        Whether :meth:`close` closes the journal and tracker (the API's
        selections opened them; a caller that passes its own keeps them).
    system : Arena, optional
        The arena :meth:`optimize` works on when given none (d3rlpy candidates);
        on resume its candidates are put where the journal left them.

    Raises
    ------
    O2OError
        If the journal diverges from what the strategy asks now, or the
        ledger's limit differs from ``problem.budget``.
    """

    strategy: Strategy
    problem: Problem
    ledger: BudgetLedger | None = None
    seed: int | np.random.Generator = 0
    journal: Journal | None = None
    tracker: Tracker | None = None
    owns: bool = False
    system: Arena | None = None
    replayed: list[tuple[Action, Outcome]] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        if self.ledger is None:
            self.ledger = BudgetLedger(self.problem.budget)
        if self.ledger.limit != self.problem.budget:
            raise O2OError(
                f"the ledger's limit {self.ledger.limit} differs from the problem's "
                f"budget {self.problem.budget}"
            )
        rng = (
            self.seed
            if isinstance(self.seed, np.random.Generator)
            else np.random.default_rng(self.seed)
        )
        self._checkpoint = [0] * self.problem.n_candidates
        self._seq = 0
        self._pending: _Pending | None = None
        self._done: Done | None = None
        self._last: int | None = None
        self._told: Outcome | None = None
        self.strategy.start(self.problem, rng)
        if self.journal is not None:
            self._resume(self.journal)
        if self.system is not None:
            for _, outcome in self.replayed:
                if isinstance(outcome, FineTuned):
                    self.system.replay_finetune(outcome.candidate, outcome.checkpoint)
                else:
                    self.system.replay_evaluate(
                        outcome.candidate, outcome.checkpoint, outcome.steps
                    )

    def _resume(self, journal: Journal) -> None:
        # Re-drive the strategy through the recorded steps, showing it the budget
        # exactly as it stood when it first asked; the journal answers, nothing runs.
        ledger = self.led
        base = ledger.spent
        for seq in range(len(journal.outcomes)):
            ledger.restore(base + journal.spent_before(seq))
            action = self.strategy.ask(ledger.remaining)
            if action is None:
                raise O2OError(
                    f"{journal.path}: resume diverged at step {seq}: the strategy stops "
                    "where the journal goes on; was the configuration changed?"
                )
            outcome = journal.recorded(seq, action)
            if outcome is None:  # pragma: no cover - seq < len(outcomes)
                raise RuntimeError("no recorded outcome")
            ledger.restore(base + journal.spent_through(seq))
            self._advance(action, outcome)
            self.replayed.append((action, outcome))
        # Charges of an attempt that never completed stay spent: those transitions happened.
        ledger.restore(base + journal.spent)
        ledger.listeners.append(journal.record_charge)

    # -- state ------------------------------------------------------------------------------
    @property
    def led(self) -> BudgetLedger:
        """The budget ledger (charged at :meth:`ask`)."""
        if self.ledger is None:  # pragma: no cover - set in __post_init__
            raise RuntimeError("no ledger")
        return self.ledger

    @property
    def spent(self) -> int:
        """Transitions charged so far."""
        return self.led.spent

    @property
    def remaining(self) -> int:
        """Transitions still available."""
        return self.led.remaining

    @property
    def history(self) -> list[HistoryStep]:
        """The strategy's history records, one per completed step."""
        return self.strategy.history

    @property
    def is_done(self) -> bool:
        """Whether the strategy has stopped (:meth:`ask` returned :class:`Done`)."""
        return self._done is not None

    def checkpoint(self, i: int) -> int:
        """How many fine-tuning iterations candidate ``i`` has had."""
        return self._checkpoint[i]

    # -- ask / tell -------------------------------------------------------------------------
    def ask(self) -> Asked:
        """The next action, charged to the budget before it is returned.

        Returns
        -------
        FineTuneAction, EvaluateAction or Done
            Asking again before telling returns the same action (charged once).

        Raises
        ------
        BudgetExceededError
            If the strategy asks for more than is left (a strategy bug: nothing is charged).
        """
        if self._done is not None:
            return self._done
        if self._pending is not None:
            return self._pending.asked
        ledger = self.led
        action = self.strategy.ask(ledger.remaining)
        if action is None:
            self._done = Done(self._result())
            if self.tracker is not None:
                self.tracker.log_result(self._done.result)
            if self.owns:
                self.close()
            return self._done
        i = action.candidate
        name = self.problem.candidates[i].name
        asked: FineTuneAction | EvaluateAction
        if isinstance(action, FineTune):
            j = self._checkpoint[i] + 1
            ledger.charge("finetune", self.problem.finetune_steps, name, j)
            asked = FineTuneAction(self._seq, i, name, j, self.problem.finetune_steps)
        else:
            steps = self.problem.eval_steps if action.steps is None else int(action.steps)
            j = self._checkpoint[i]
            ledger.charge("evaluate", steps, name, j)
            asked = EvaluateAction(self._seq, i, name, j, steps)
        self._pending = _Pending(asked, action)
        return asked

    def tell(self, action: FineTuneAction | EvaluateAction, result: Told) -> None:
        """Report the result of the asked ``action``.

        Parameters
        ----------
        action : FineTuneAction or EvaluateAction
            The action :meth:`ask` returned.
        result : FineTuneResult, EvaluateResult, FineTuned or Evaluation
            What the work gave: a :class:`FineTuneResult` / :class:`EvaluateResult`
            from the caller's own system, or the arena's outcome.

        Raises
        ------
        SelectionError
            One line, with nothing recorded and nothing charged: the selection is
            finished, the action was not the one asked, the result is of the
            other kind, its step count differs from the asked one, or a return
            is not finite.  The action stays asked; tell it again.
        """
        if self._done is not None:
            raise SelectionError(
                f"step {getattr(action, 'seq', '?')}: the selection is finished "
                f"(it selected {self._done.result.name!r}); nothing is recorded"
            )
        if self._pending is None:
            raise SelectionError(f"{action!r} was not asked: nothing is pending; call ask() first")
        if action != self._pending.asked:
            raise SelectionError(
                f"{action!r} was not asked; the pending action is {self._pending.asked!r}"
            )
        outcome = self._outcome(self._pending.asked, result)
        strategy_action = self._pending.action
        if self.journal is not None:
            self.journal.record_outcome(self._seq, strategy_action, outcome)
        n_hist = len(self.history)
        self._advance(strategy_action, outcome)
        self._pending = None
        self._told = outcome
        if self.tracker is not None:
            self.tracker.log_step(self._step_log(action, outcome, n_hist))

    def _advance(self, action: Action, outcome: Outcome) -> None:
        """The strategy hears ``outcome``; checkpoints and the step number move on."""
        self.strategy.tell(action, outcome)
        if isinstance(outcome, FineTuned):
            self._checkpoint[outcome.candidate] = outcome.checkpoint
        self._seq += 1

    def _outcome(self, asked: FineTuneAction | EvaluateAction, result: Any) -> Outcome:
        """``result`` checked against ``asked`` and turned into the strategy's outcome."""
        at = f"step {asked.seq} ({asked.kind} {asked.name!r})"
        if isinstance(asked, FineTuneAction):
            return _finetuned(at, asked, result)
        return _evaluated(at, asked, result)

    def _step_log(
        self, asked: FineTuneAction | EvaluateAction, outcome: Outcome, n: int
    ) -> StepLog:
        est: float | None
        if isinstance(outcome, Evaluation):
            est = outcome.estimate
        else:
            est = float(np.mean(outcome.train_returns)) if outcome.train_returns else None
        new = self.history[n:]
        ucb = new[-1].max_ucb if new and isinstance(new[-1], OursStep) else None
        switch = self._last is not None and self._last != asked.candidate
        self._last = asked.candidate
        return StepLog(
            asked.seq,
            asked.kind,
            asked.name,
            asked.candidate,
            self._checkpoint[asked.candidate],
            asked.steps,
            self.spent,
            self.led.limit,
            est,
            ucb,
            switch,
        )

    # -- results ----------------------------------------------------------------------------
    def _result(self) -> SelectionResult:
        i, j, est = self.strategy.recommend()
        return SelectionResult(
            strategy=self.strategy.name,
            candidate=i,
            name=self.problem.candidates[i].name,
            checkpoint=j,
            estimate=est,
            spent=self.spent,
            budget=self.led.limit,
            history=self.strategy.history,
        )

    def result(self) -> SelectionResult:
        """The selected policy (candidate, checkpoint, estimate) and the history.

        Raises
        ------
        SelectionError
            If the strategy has not stopped yet (:meth:`ask` until it returns :class:`Done`).
        """
        if self._done is None:
            raise SelectionError(
                f"the selection is not finished ({self.spent} of {self.led.limit} transitions "
                "spent); ask() until it returns Done"
            )
        return self._done.result

    def optimize(
        self,
        system: Arena | Callable[[FineTuneAction | EvaluateAction], Told] | None = None,
        on_event: Callable[[Action, Outcome], None] | None = None,
    ) -> SelectionResult:
        """Ask, do, tell until the strategy stops; return :meth:`result`.

        Parameters
        ----------
        system : Arena or callable, optional
            An :class:`~o2o_select.core.arena.Arena` (its paid-for work is
            done: the charge was made at ask), or a callable that takes the
            asked action and returns its result (:class:`FineTuneResult` /
            :class:`EvaluateResult`); default the selection's own
            :attr:`system` (d3rlpy candidates).
        on_event : callable, optional
            Called with the strategy's action and outcome after each step.
        """
        system = self.system if system is None else system
        if system is None:
            raise SelectionError("optimize() needs a system: an Arena or a callable")
        while True:
            asked = self.ask()
            if isinstance(asked, Done):
                return asked.result
            pending = self._pending
            if isinstance(system, Arena):
                result: Told = (
                    system.finetune_paid(asked.candidate)
                    if isinstance(asked, FineTuneAction)
                    else system.evaluate_paid(asked.candidate, asked.steps)
                )
            else:
                result = system(asked)
            self.tell(asked, result)
            if on_event is not None and pending is not None and self._told is not None:
                on_event(pending.action, self._told)

    def close(self) -> None:
        """Close the journal, the tracker and the system (where this selection opened them)."""
        if self.journal is not None:
            self.journal.close()
        if self.tracker is not None:
            self.tracker.close()
        close = getattr(self.system, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> Selection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _same_policy(at: str, result: FineTuned | Evaluation, asked: AskedWork) -> None:
    """An arena's outcome must be for the asked candidate and checkpoint."""
    if (result.candidate, result.checkpoint) != (asked.candidate, asked.checkpoint):
        raise SelectionError(
            f"{at}: told candidate {result.candidate} checkpoint {result.checkpoint}, "
            f"asked candidate {asked.candidate} checkpoint {asked.checkpoint}"
        )


def _wrong_type(at: str, result: object, takes: str) -> SelectionError:
    return SelectionError(f"{at}: told a {type(result).__name__}; this step takes {takes}")


def _finetuned(at: str, asked: FineTuneAction, result: object) -> FineTuned:
    if isinstance(result, FineTuned):
        _same_policy(at, result, asked)
    elif isinstance(result, FineTuneResult):
        _check_steps(at, result.steps, asked.steps)
    else:
        raise _wrong_type(at, result, "a FineTuneResult(steps, train_returns)")
    returns = _returns(at, "train_returns", result.train_returns, allow_empty=True)
    return FineTuned(asked.candidate, asked.checkpoint, returns)


def _evaluated(at: str, asked: EvaluateAction, result: object) -> Evaluation:
    if isinstance(result, Evaluation):
        _same_policy(at, result, asked)
        _check_steps(at, result.steps, asked.steps)
        if not _finite(result.estimate):
            raise SelectionError(f"{at}: the estimate {result.estimate!r} is not finite")
        if not is_int(result.n_episodes, 0):
            raise SelectionError(f"{at}: n_episodes {result.n_episodes!r} is not a count")
        if result.sd is not None and not (_finite(result.sd) and result.sd >= 0):
            raise SelectionError(f"{at}: sd {result.sd!r} is not a finite non-negative number")
        return result
    if not isinstance(result, EvaluateResult):
        raise _wrong_type(at, result, "an EvaluateResult(steps, returns)")
    _check_steps(at, result.steps, asked.steps)
    r = np.asarray(_returns(at, "returns", result.returns, allow_empty=False), dtype=float)
    return Evaluation(
        asked.candidate, asked.checkpoint, float(r.mean()), len(r), asked.steps, float(r.std())
    )


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check_steps(at: str, told: object, asked: int) -> None:
    if not is_int(told, 0) or told != asked:
        raise SelectionError(f"{at}: told {told!r} transitions, asked {asked}")


def _returns(at: str, what: str, values: Any, allow_empty: bool) -> tuple[float, ...]:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise SelectionError(f"{at}: {what} must be a sequence of numbers, got {values!r}")
    out = []
    for k, v in enumerate(values):
        if isinstance(v, np.generic):
            v = v.item()
        if not _finite(v):
            raise SelectionError(f"{at}: {what}[{k}] = {v!r} is not a finite number")
        out.append(float(v))
    if not out and not allow_empty:
        raise SelectionError(f"{at}: an evaluation needs at least one episode return")
    return tuple(out)


def check_storage(path: str | Path, header: dict[str, Any]) -> None:
    """Refuse a storage file written by another selection (one line naming a field).

    Parameters
    ----------
    path : str or Path
        The journal file (nothing to check when it does not exist yet).
    header : dict
        This selection's header (what :class:`~o2o_select.core.journal.Journal` writes first).
    """
    p = Path(path)
    if not p.is_file():
        return
    try:
        with p.open(encoding="utf-8") as f:
            first = json.loads(f.readline() or "null")
    except (OSError, UnicodeDecodeError, ValueError):
        raise O2OError(f"{p}: not a selection's storage (its first line is not JSON)") from None
    if not isinstance(first, dict) or first.get("event") != "header":
        raise O2OError(f"{p}: not a selection's storage (no header line)")
    # "chain" is the line's own hash (the journal checks it), not a setting
    skip = ("event", "format", "chain")
    keys = [*header, *(k for k in first if k not in header and k not in skip)]
    for k in keys:  # the header's own order: the most telling field first
        if first.get(k) != header.get(k):
            raise O2OError(
                f"{p}: written by another selection ({k} = {first.get(k)!r} there, "
                f"{header.get(k)!r} here); use a new storage path or the same settings"
            )

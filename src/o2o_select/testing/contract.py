"""The contract every selection strategy keeps, as checks a test suite runs.

Each check takes a *factory*: a callable with no arguments that returns a
fresh, unstarted :class:`~o2o_select.core.strategies.Strategy` (the class
itself, ``lambda: MyStrategy(config)``, ``functools.partial(make_strategy,
"etc")``).  It drives the strategy through
:func:`~o2o_select.core.strategies.run_strategy` on
:class:`~o2o_select.testing.ScriptedArena` instances and raises
:class:`ContractViolation` (an :class:`AssertionError`, so pytest reports a
failure, not an error) naming the check and what broke.  The checks:

``budget``
    Under any answers of the arena (hypothesis draws every estimate, episode
    count, spread and exploration return as the run asks for it, and the
    pool, step sizes and budget), a budget below the strategy's minimum is
    refused before anything is spent, and otherwise the strategy never asks
    for more than is left, spends at most the budget, and selects a
    candidate and a checkpoint that exists.
``resume``
    Cut the journal of a run after any line and resume from it: cut between
    two actions, the resumed run is the uninterrupted one (same history,
    same selection, same spend); cut inside an action (its charge written,
    its outcome not), the resumed run stays within budget, spends what its
    journal says, and resuming it again changes nothing.
``history``
    The result and its history records go through strict JSON and
    ``SelectionResult.from_dict`` unchanged; each record's ``spent`` is
    non-decreasing and at most what the run spent.
``minimum``
    :meth:`~o2o_select.core.strategies.Strategy.minimum_budget` is a
    non-negative integer; one transition less is refused with
    :class:`~o2o_select.core.errors.BudgetError` (one line naming the
    strategy) before anything is spent, and the minimum itself runs.
``determinism``
    The same seed gives the same run: the same actions, history and selection.

The checks are :data:`CHECKS` (name -> function); :func:`check_strategy` runs
them all.  ``budget`` needs hypothesis (the ``dev`` extra:
``pip install o2o-select[dev]``), imported only when it runs; nothing here
needs pytest.  Warnings a strategy raises while it runs (forecast fallbacks)
are not part of the contract and are silenced.

Examples
--------
In a test module::

    import pytest
    from o2o_select.testing import CHECKS

    @pytest.mark.parametrize("check", sorted(CHECKS))
    def test_my_strategy_keeps_the_contract(check):
        CHECKS[check](MyStrategy)
"""

from __future__ import annotations

import json
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.arena import Evaluation
from o2o_select.core.errors import BudgetError, BudgetExceededError
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.core.journal import Journal
from o2o_select.core.strategies.base import SelectionResult, Strategy, run_strategy
from o2o_select.core.strategies.records import HistoryStep
from o2o_select.testing.arena import ScriptedArena

#: What the checks take: a callable that returns a fresh, unstarted strategy.
StrategyFactory = Callable[[], Strategy]


class ContractViolation(AssertionError):
    """A strategy broke its contract; the message names the check and what broke."""


@dataclass(frozen=True)
class Scenario:
    """A small scripted selection problem the checks run strategies on.

    Attributes
    ----------
    n_candidates, finetune_steps, eval_steps : int
        ``K`` and the step sizes.
    extra_budget : int
        Transitions on top of the strategy's minimum budget.
    seed : int
        Seeds the script (values, OPE, spreads, exploration returns) and the run.
    """

    n_candidates: int = 3
    finetune_steps: int = 10
    eval_steps: int = 10
    extra_budget: int = 100
    seed: int = 0

    def budget(self, cls: type[Strategy]) -> int:
        """The scenario's budget for strategy class ``cls``: its minimum plus ``extra_budget``."""
        k, ft, ev = self.n_candidates, self.finetune_steps, self.eval_steps
        return cls.minimum_budget(ft, ev, k) + self.extra_budget

    def arena(self, budget: int) -> ScriptedArena:
        """A fresh arena of the scenario with ``budget`` transitions.

        Values are random walks, each candidate with its own drift, so
        fine-tuning helps some and hurts others; evaluations report two
        episodes and a spread; most iterations complete exploration episodes.
        """
        rng = np.random.default_rng(self.seed)
        k = self.n_candidates
        width = budget // self.finetune_steps + 2
        drift = rng.normal(0, 1, (k, 1))
        values = np.cumsum(rng.normal(0, 1, (k, width)) + drift, axis=1)
        sd = rng.uniform(0, 2, (k, width))
        train = {
            (i, j): tuple(values[i, j] + rng.normal(0, 1, int(rng.integers(0, 3))))
            for i in range(k)
            for j in range(1, width)
        }
        probes = rng.normal(size=(k, 4))
        return ScriptedArena(
            values,
            ope=rng.normal(0, 1, k),
            budget=budget,
            behavior_value=float(values[:, 0].mean()),
            finetune_steps=self.finetune_steps,
            eval_steps=self.eval_steps,
            train=train,
            episodes=2,
            sd=sd,
            random_value=float(values.min()) - 1.0,
            probe_actions=probes,
        )


#: The scenarios of ``resume``, ``history`` and ``determinism``: a pool of three with
#: equal step sizes, one with evaluations shorter than iterations, and a single candidate.
SCENARIOS = (
    Scenario(extra_budget=70),
    Scenario(n_candidates=4, finetune_steps=10, eval_steps=4, extra_budget=50, seed=1),
    Scenario(n_candidates=1, finetune_steps=5, eval_steps=5, extra_budget=20, seed=2),
)


def _label(factory: StrategyFactory) -> str:
    return repr(getattr(_class_of(factory), "name", type(factory).__name__))


def _class_of(factory: StrategyFactory) -> type[Strategy]:
    return type(factory())


def _run(
    factory: StrategyFactory,
    arena: ScriptedArena,
    seed: int,
    journal: Journal | None = None,
    check: str = "",
) -> SelectionResult:
    """One run; a request past the budget or any exception is a violation of ``check``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return run_strategy(factory(), arena, seed=seed, journal=journal)
        except BudgetExceededError as err:
            raise ContractViolation(
                f"{check}: strategy {_label(factory)} asked for more than the budget had left "
                f"({err})"
            ) from err
        except ContractViolation:
            raise
        except Exception as err:
            raise ContractViolation(
                f"{check}: strategy {_label(factory)} raised {type(err).__name__}: {err}"
            ) from err


def _fingerprint(res: SelectionResult, arena: ScriptedArena) -> dict[str, Any]:
    """What two runs must share to be the same run."""
    d = res.to_dict()
    d["calls"] = list(arena.calls)
    d["charges"] = [(c.kind, c.steps, c.candidate, c.checkpoint) for c in arena.ledger.charges]
    return d


def _check_spend(check: str, who: str, res: SelectionResult, arena: ScriptedArena) -> None:
    led = arena.ledger
    charged = sum(c.steps for c in led.charges)
    if not (res.spent == led.spent == charged and res.spent <= led.limit):
        raise ContractViolation(
            f"{check}: strategy {who} reports spent {res.spent}, its ledger {led.spent} "
            f"(charges {charged}), budget {led.limit}"
        )
    if not 0 <= res.candidate < arena.n_candidates:
        raise ContractViolation(f"{check}: strategy {who} selected candidate {res.candidate}")
    if not 0 <= res.checkpoint <= arena.checkpoint(res.candidate):
        raise ContractViolation(
            f"{check}: strategy {who} selected checkpoint {res.checkpoint} of candidate "
            f"{res.candidate}, which has {arena.checkpoint(res.candidate)} iterations"
        )


# -- budget ---------------------------------------------------------------------------------
class _AnsweringArena(ScriptedArena):
    """A scripted arena whose every answer is drawn (by hypothesis) when it is asked for."""

    def __init__(self, draw: Callable[[Any], Any], st: Any, **kw: Any) -> None:
        super().__init__(**kw)
        self._draw = draw
        self._st = st

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        st = self._st
        values = self._draw(st.lists(st.floats(-1e6, 1e6), max_size=3))
        return tuple(float(v) for v in values)

    def perform_evaluate(self, i: int, j: int, steps: int) -> Evaluation:
        self.calls.append(("evaluate", i))
        st = self._st
        estimate = self._draw(st.floats(-1e6, 1e6))
        n = self._draw(st.integers(1, 5))
        sd = self._draw(st.none() | st.floats(0, 1e4))
        return Evaluation(i, j, float(estimate), int(n), steps, sd)


def check_budget(factory: StrategyFactory, max_examples: int = 30) -> None:
    """The budget is a hard limit under any arena answers (hypothesis; needs the dev extra).

    Parameters
    ----------
    factory : callable
        Returns a fresh, unstarted strategy.
    max_examples : int
        Hypothesis examples (derandomized: the same examples on every run).

    Raises
    ------
    ContractViolation
        On the first example (shrunk) where a budget below the minimum is not
        refused before spending, the strategy asks for more than is left, the
        spend disagrees with the ledger or exceeds the budget, or the selected
        policy does not exist.
    """
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import strategies as st

    cls = _class_of(factory)
    who = _label(factory)

    @settings(
        max_examples=max_examples,
        deadline=None,
        derandomize=True,
        database=None,
        report_multiple_bugs=False,  # one ContractViolation, the first (shrunk) failure
        phases=[Phase.explicit, Phase.generate, Phase.shrink],
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.large_base_example,
        ],
    )
    @given(st.data())
    def prop(data: Any) -> None:
        k = data.draw(st.integers(1, 4), label="n_candidates")
        ft = data.draw(st.integers(1, 30), label="finetune_steps")
        ev = data.draw(st.integers(1, 30), label="eval_steps")
        need = cls.minimum_budget(ft, ev, k)
        # One example in four (where there is one) below the minimum, the others at or above it.
        below = need > 0 and data.draw(st.integers(0, 3), label="below minimum") == 0
        budget = data.draw(
            st.integers(max(0, need - 5), need - 1)
            if below
            else st.integers(need, need + 8 * (ft + ev)),
            label="budget",
        )
        seed = data.draw(st.integers(0, 2**16), label="seed")
        rng = np.random.default_rng(seed)
        width = budget // ft + 2
        arena = _AnsweringArena(
            data.draw,
            st,
            values=rng.normal(0, 10, (k, width)),
            ope=[data.draw(st.floats(-1e6, 1e6), label=f"ope[{i}]") for i in range(k)],
            budget=budget,
            behavior_value=data.draw(st.floats(-1e6, 1e6), label="behavior_value"),
            finetune_steps=ft,
            eval_steps=ev,
            random_value=data.draw(st.none() | st.floats(-1e6, 1e6), label="random_value"),
            probe_actions=rng.normal(size=(k, 3)),
        )
        if budget < need:
            try:
                _run(factory, arena, seed, check="budget")
            except ContractViolation as err:
                cause = err.__cause__
                refused = isinstance(cause, BudgetError) and not isinstance(
                    cause, BudgetExceededError
                )
                if refused and arena.ledger.spent == 0:
                    return
                raise
            raise ContractViolation(
                f"budget: strategy {who} ran on budget {budget}, below its minimum {need}"
            )
        res = _run(factory, arena, seed, check="budget")
        _check_spend("budget", who, res, arena)

    prop()


# -- resume ---------------------------------------------------------------------------------
def check_resume(factory: StrategyFactory, scenarios: tuple[Scenario, ...] = SCENARIOS) -> None:
    """A run resumed from any prefix of its journal is the run (or, cut mid-action, within budget).

    Raises
    ------
    ContractViolation
        If a resume from a cut between actions differs from the uninterrupted
        run, or one from a cut inside an action overspends, disagrees with its
        journal or is not itself reproducible.
    """
    cls = _class_of(factory)
    who = _label(factory)
    with tempfile.TemporaryDirectory(prefix="o2o-contract-") as tmp:
        for n, sc in enumerate(scenarios):
            budget = sc.budget(cls)
            full = Path(tmp) / f"full-{n}.jsonl"
            journal = Journal(full)
            ref = _run(factory, sc.arena(budget), sc.seed, journal, check="resume")
            journal.close()
            want = ref.to_dict()
            lines = full.read_text(encoding="utf-8").splitlines(keepends=True)
            for cut in range(len(lines) + 1):
                path = Path(tmp) / f"cut-{n}-{cut}.jsonl"
                atomic_write_text(path, "".join(lines[:cut]))
                mid_action = cut > 0 and json.loads(lines[cut - 1])["event"] == "charge"
                where = f"scenario {n}, journal cut after line {cut} of {len(lines)}"
                arena = sc.arena(budget)
                j = Journal(path)
                got = _run(factory, arena, sc.seed, j, check="resume")
                j.close()
                if not mid_action:
                    if got.to_dict() != want:
                        raise ContractViolation(
                            f"resume: strategy {who}, {where}: resumed to candidate "
                            f"{got.candidate} checkpoint {got.checkpoint} spent {got.spent} "
                            f"({len(got.history)} steps), the uninterrupted run to "
                            f"{ref.candidate} / {ref.checkpoint} / {ref.spent} "
                            f"({len(ref.history)} steps)"
                        )
                    continue
                again_arena = sc.arena(budget)
                j = Journal(path)
                again = _run(factory, again_arena, sc.seed, j, check="resume")
                spent = j.spent
                j.close()
                if not (got.spent == spent == arena.ledger.spent <= budget):
                    raise ContractViolation(
                        f"resume: strategy {who}, {where} (inside an action): spent "
                        f"{got.spent}, its journal {spent}, budget {budget}"
                    )
                if again.to_dict() != got.to_dict() or again_arena.calls:
                    raise ContractViolation(
                        f"resume: strategy {who}, {where} (inside an action): resuming the "
                        "finished run again changed it or did more work"
                    )


# -- history --------------------------------------------------------------------------------
def check_history(factory: StrategyFactory, scenarios: tuple[Scenario, ...] = SCENARIOS) -> None:
    """The result and its history survive strict JSON and reload equal.

    Raises
    ------
    ContractViolation
        If the result is not strict JSON, does not reload equal, or a
        record's ``spent`` decreases or exceeds the run's spend.
    """
    cls = _class_of(factory)
    who = _label(factory)
    for n, sc in enumerate(scenarios):
        res = _run(factory, sc.arena(sc.budget(cls)), sc.seed, check="history")
        bad = [h for h in res.history if not isinstance(h, HistoryStep)]
        if bad:
            raise ContractViolation(
                f"history: strategy {who} recorded a {type(bad[0]).__name__}, not a HistoryStep"
            )
        try:
            text = json.dumps(res.to_dict(), allow_nan=False)
            back = SelectionResult.from_dict(json.loads(text))
        except (TypeError, ValueError) as err:
            raise ContractViolation(
                f"history: strategy {who}, scenario {n}: the result is not strict JSON ({err})"
            ) from err
        if back != res:
            diff = next(
                (
                    k
                    for k, (a, b) in enumerate(zip(back.history, res.history, strict=False))
                    if a != b
                ),
                None,
            )
            raise ContractViolation(
                f"history: strategy {who}, scenario {n}: the reloaded result differs"
                + ("" if diff is None else f" (history record {diff})")
            )
        spent = [h.spent for h in res.history]
        if any(b < a for a, b in zip(spent, spent[1:], strict=False)) or any(
            s > res.spent or s < 0 for s in spent
        ):
            raise ContractViolation(
                f"history: strategy {who}, scenario {n}: the records' spent {spent} is not "
                f"non-decreasing within [0, {res.spent}]"
            )


# -- minimum budget -------------------------------------------------------------------------
def check_minimum(factory: StrategyFactory) -> None:
    """A budget one below the declared minimum is refused; the minimum itself runs.

    Raises
    ------
    ContractViolation
        If the minimum is not a non-negative integer, one below it runs or
        spends, its refusal is not a one-line :class:`BudgetError` naming the
        strategy, or the minimum itself fails or overspends.
    """
    cls = _class_of(factory)
    who = _label(factory)
    for k, ft, ev in ((1, 10, 10), (3, 10, 3), (4, 3, 10)):
        need = cls.minimum_budget(ft, ev, k)
        if isinstance(need, bool) or not isinstance(need, int) or need < 0:
            raise ContractViolation(
                f"minimum: strategy {who}: minimum_budget({ft}, {ev}, {k}) = {need!r}, "
                "not an integer >= 0"
            )
        sc = Scenario(n_candidates=k, finetune_steps=ft, eval_steps=ev, extra_budget=0)
        if need > 0:
            arena = sc.arena(need - 1)
            try:
                _run(factory, arena, 0, check="minimum")
            except ContractViolation as err:
                cause = err.__cause__
                if not isinstance(cause, BudgetError) or isinstance(cause, BudgetExceededError):
                    raise
                msg = str(cause)
                if "\n" in msg or getattr(cls, "name", "?") not in msg or arena.ledger.spent:
                    raise ContractViolation(
                        f"minimum: strategy {who}: below the minimum, the refusal "
                        f"{msg!r} is not one line naming the strategy before any spending"
                    ) from cause
            else:
                raise ContractViolation(
                    f"minimum: strategy {who} ran on budget {need - 1}, below its declared "
                    f"minimum {need} (K={k}, finetune_steps={ft}, eval_steps={ev})"
                )
        arena = sc.arena(need)
        res = _run(factory, arena, 0, check="minimum")
        _check_spend("minimum", who, res, arena)


# -- determinism ----------------------------------------------------------------------------
def check_determinism(
    factory: StrategyFactory, scenarios: tuple[Scenario, ...] = SCENARIOS
) -> None:
    """Two runs with the same seed are the same run.

    Raises
    ------
    ContractViolation
        If the actions, charges, history or selection of two runs with one seed differ.
    """
    cls = _class_of(factory)
    who = _label(factory)
    for n, sc in enumerate(scenarios):
        budget = sc.budget(cls)
        runs = []
        for _ in range(2):
            arena = sc.arena(budget)
            runs.append(_fingerprint(_run(factory, arena, sc.seed, check="determinism"), arena))
        if runs[0] != runs[1]:
            what = next(k for k in runs[0] if runs[0][k] != runs[1][k])
            raise ContractViolation(
                f"determinism: strategy {who}, scenario {n}: two runs with seed {sc.seed} "
                f"differ in {what}"
            )


#: The contract: check name -> check (each takes a strategy factory).
CHECKS: dict[str, Callable[[StrategyFactory], None]] = {
    "budget": check_budget,
    "resume": check_resume,
    "history": check_history,
    "minimum": check_minimum,
    "determinism": check_determinism,
}


def check_strategy(factory: StrategyFactory, skip: tuple[str, ...] = ()) -> None:
    """Run every check of :data:`CHECKS` on the strategy ``factory`` makes.

    Parameters
    ----------
    factory : callable
        Returns a fresh, unstarted strategy.
    skip : tuple of str
        Checks not to run (names of :data:`CHECKS`).

    Raises
    ------
    ContractViolation
        From the first check that fails.
    ValueError
        If ``skip`` names an unknown check.
    """
    unknown = sorted(set(skip) - set(CHECKS))
    if unknown:
        raise ValueError(f"unknown checks {unknown}; the checks are {sorted(CHECKS)}")
    for name, check in CHECKS.items():
        if name not in skip:
            check(factory)


__all__ = [
    "CHECKS",
    "SCENARIOS",
    "ContractViolation",
    "Scenario",
    "StrategyFactory",
    "check_budget",
    "check_determinism",
    "check_history",
    "check_minimum",
    "check_resume",
    "check_strategy",
]

"""The public ask/tell API: a selection driven by hand equals run_strategy on a bank.

The "system" here is scripted from a recorded curve bank: it answers each asked
evaluation with episode returns drawn as :class:`BankArena` draws them and each
fine-tuning iteration with the bank's exploration returns, through the public
types only (``FineTuneResult`` / ``EvaluateResult``).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import o2o_select
from o2o_select.core.bank import BankArena, load_bank
from o2o_select.core.errors import BudgetError, ConfigError, O2OError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.selection import SelectionError
from o2o_select.core.strategies import make_strategy, run_strategy, step_to_dict

BANK = (
    Path(__file__).resolve().parents[2]
    / "benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz"
)


class BankSystem:
    """An external system scripted from a bank: answers actions, knows nothing of budgets."""

    def __init__(self, bank, rng):
        self.bank, self.rng, self.calls = bank, rng, []

    def __call__(self, action):
        self.calls.append((action.kind, action.name, action.checkpoint))
        ck = self.bank.candidates[action.candidate].checkpoints[action.checkpoint]
        if action.kind == "finetune":
            tr = () if ck.train is None else tuple(float(x) for x in ck.train.returns)
            return o2o_select.FineTuneResult(action.steps, tr)
        ep = ck.eval
        order = self.rng.permutation(len(ep))
        reached = np.cumsum(ep.lengths[order])
        n = min(int(np.searchsorted(reached, action.steps, side="left")) + 1, len(ep))
        return o2o_select.EvaluateResult(action.steps, [float(x) for x in ep.returns[order[:n]]])


def _reference(bank, strategy, budget, strategy_seed, arena_seed):
    arena = BankArena(bank, BudgetLedger(budget), np.random.default_rng(arena_seed))
    return run_strategy(make_strategy(strategy), arena, seed=strategy_seed)


@pytest.mark.parametrize("strategy", ["recommended", "ours", "oe", "halving"])
def test_a_selection_by_hand_equals_run_strategy_on_the_bank(strategy):
    bank = load_bank(str(BANK))
    budget = 8000
    sel = o2o_select.create_selection(
        {c.name: c.ope for c in bank.candidates},
        behavior_value=bank.behavior_value,
        budget=budget,
        finetune_steps=bank.finetune_steps,
        eval_steps=bank.eval_steps,
        strategy=strategy,
        seed=3,
        random_value=bank.random_value,
    )
    system = BankSystem(bank, np.random.default_rng(11))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while not isinstance(action := sel.ask(), o2o_select.Done):
            assert sel.remaining >= 0 and sel.spent <= budget
            sel.tell(action, system(action))
        ref = _reference(bank, strategy, budget, 3, 11)
    got = sel.result()
    assert [step_to_dict(h) for h in got.history] == [step_to_dict(h) for h in ref.history]
    assert (got.candidate, got.checkpoint, got.estimate, got.spent) == (
        ref.candidate,
        ref.checkpoint,
        ref.estimate,
        ref.spent,
    )
    # The system did exactly the asked work: one call per charge.
    assert len(system.calls) == len(sel.ledger.charges)


def test_import_o2o_select_stays_light_and_the_core_api_needs_no_torch():
    code = (
        "import sys, o2o_select; o2o_select.create_selection({'a': 1.0}, 0.0, 20, 10, 10, 'oe');"
        "print(sorted(m for m in ('torch', 'gymnasium', 'd3rlpy', 'ray') if m in sys.modules))"
    )
    import subprocess

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _small(**kw):
    args = dict(
        candidates={"a": 1.0, "b": 2.0, "c": 0.5},
        behavior_value=0.0,
        budget=200,
        finetune_steps=10,
        eval_steps=10,
        strategy="ours",
        seed=1,
    )
    args.update(kw)
    return o2o_select.create_selection(**args)


def _answer(action, value=1.0):
    if action.kind == "finetune":
        return o2o_select.FineTuneResult(action.steps, (value,))
    return o2o_select.EvaluateResult(action.steps, [value + action.checkpoint, value])


def _drive(sel, stop_after=None, between=False):
    """Ask and tell to the end, or stop at the ``stop_after``-th action (asked, or not: between)."""
    n = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while True:
            if between and n == stop_after:
                return None
            action = sel.ask()
            if isinstance(action, o2o_select.Done):
                break
            if stop_after is not None and n == stop_after:
                return None
            sel.tell(action, _answer(action, 0.1 * action.candidate))
            n += 1
    return sel.result()


def test_asking_twice_returns_the_same_action_charged_once():
    sel = _small()
    a = sel.ask()
    spent = sel.spent
    assert sel.ask() == a and sel.spent == spent == a.steps


def test_the_budget_is_charged_at_ask_and_never_exceeded():
    sel = _small(budget=205)
    res = _drive(sel)
    assert res.spent == sel.spent <= 205
    assert sum(c.steps for c in sel.ledger.charges) == res.spent


def _one_line(err):
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_bad_tells_are_refused_in_one_line_and_change_nothing(tmp_path):
    path = tmp_path / "sel.jsonl"
    sel = _small(storage=path, strategy="oe")
    a = sel.ask()
    spent, n_hist = sel.spent, len(sel.history)
    wrong = type(a)(a.seq + 1, a.candidate, a.name, a.checkpoint, a.steps)
    cases = [
        (wrong, _answer(a), "was not asked"),
        (a, o2o_select.EvaluateResult(a.steps + 1, [1.0]), f"told {a.steps + 1} transitions"),
        (a, o2o_select.EvaluateResult(a.steps, [1.0, float("nan")]), "returns[1] = nan"),
        (a, o2o_select.EvaluateResult(a.steps, [float("inf")]), "is not a finite number"),
        (a, o2o_select.EvaluateResult(a.steps, []), "at least one episode return"),
        (a, o2o_select.FineTuneResult(a.steps), "this step takes an EvaluateResult"),
        (a, o2o_select.EvaluateResult(-5, [1.0]), "told -5 transitions"),
    ]
    assert a.kind == "evaluate"  # OE evaluates the pretrained candidates
    for action, result, needle in cases:
        with pytest.raises(SelectionError) as err:
            sel.tell(action, result)
        assert needle in _one_line(err), (needle, str(err.value))
        assert sel.spent == spent and len(sel.history) == n_hist
        assert sel.journal is not None and len(sel.journal.outcomes) == 0
    # Negative returns are returns (Pendulum's all are); the action is still asked.
    sel.tell(a, o2o_select.EvaluateResult(a.steps, [-3.0, -1.0]))
    assert sel.history[-1].estimate == -2.0 and sel.spent == spent
    with pytest.raises(SelectionError, match="was not asked: nothing is pending"):
        sel.tell(a, o2o_select.EvaluateResult(a.steps, [1.0]))
    assert len(sel.journal.outcomes) == 1 and sel.spent == spent


def test_a_finished_selection_refuses_results_and_gives_its_result():
    sel = _small()
    with pytest.raises(SelectionError, match="not finished"):
        sel.result()
    res = _drive(sel)
    done = sel.ask()
    assert isinstance(done, o2o_select.Done) and done.result is res
    last = o2o_select.EvaluateAction(99, 0, "a", 0, 10)
    spent = sel.spent
    with pytest.raises(SelectionError) as err:
        sel.tell(last, o2o_select.EvaluateResult(10, [1.0]))
    assert "the selection is finished" in _one_line(err) and sel.spent == spent


def test_a_fine_tune_told_with_the_wrong_step_count_is_refused():
    sel = _small(strategy="ft", budget=40)
    a = sel.ask()
    assert a.kind == "finetune" and a.checkpoint == 1
    with pytest.raises(SelectionError, match=r"told 9 transitions, asked 10"):
        sel.tell(a, o2o_select.FineTuneResult(9))
    with pytest.raises(SelectionError, match=r"train_returns\[0\] = nan"):
        sel.tell(a, o2o_select.FineTuneResult(10, [float("nan")]))
    sel.tell(a, o2o_select.FineTuneResult(10))
    assert sel.checkpoint(a.candidate) == 1 and sel.spent == 10


def test_resume_from_storage_continues_where_it_stopped(tmp_path):
    ref = _drive(_small())
    path = tmp_path / "sel.jsonl"
    first = _small(storage=path)
    assert _drive(first, stop_after=5, between=True) is None
    first.close()
    again = _small(storage=path)
    assert len(again.replayed) == 5 and again.spent == first.spent
    res = _drive(again)
    assert [step_to_dict(h) for h in res.history] == [step_to_dict(h) for h in ref.history]
    assert (res.candidate, res.checkpoint, res.spent) == (ref.candidate, ref.checkpoint, ref.spent)
    # A finished storage resumes to the same result without asking anything.
    done = _small(storage=path)
    assert isinstance(done.ask(), o2o_select.Done)
    assert done.result().history == res.history


def test_an_asked_but_untold_action_stays_spent_on_resume(tmp_path):
    path = tmp_path / "sel.jsonl"
    first = _small(storage=path)
    assert _drive(first, stop_after=5) is None  # the 6th action was asked (charged), never told
    history, asked_spent = list(first.history), first.spent
    first.close()
    again = _small(storage=path)
    assert len(again.replayed) == 5 and again.history == history
    # Those transitions may have happened on the system: they stay spent.
    assert again.spent == asked_spent
    assert _drive(again).spent <= 200


def test_a_storage_written_by_another_selection_is_refused(tmp_path):
    path = tmp_path / "sel.jsonl"
    _drive(_small(storage=path), stop_after=2)
    lines = path.read_text()
    for kw, needle in (
        ({"budget": 300}, "budget = 200 there, 300 here"),
        ({"strategy": "oe"}, "strategy = 'ours' there, 'oe' here"),
        ({"candidates": {"a": 1.0, "b": 2.0}}, "candidates = "),
        ({"seed": 2}, "seed = 1 there, 2 here"),
    ):
        with pytest.raises(O2OError) as err:
            _small(storage=path, **kw)
        assert "written by another selection" in _one_line(err) and needle in str(err.value)
        assert path.read_text() == lines
    (tmp_path / "x.jsonl").write_text("not json\n")
    with pytest.raises(O2OError, match="not a selection's storage"):
        _small(storage=tmp_path / "x.jsonl")


@pytest.mark.parametrize(
    "kw, error, needle",
    [
        ({"candidates": {}}, ConfigError, "at least one candidate"),
        ({"candidates": {"a": float("nan")}}, ConfigError, "not a finite number"),
        ({"candidates": [("a", 1.0), ("a", 2.0)]}, ConfigError, "appears twice"),
        ({"candidates": {"a": "x"}}, ConfigError, "neither an OPE score nor a d3rlpy model"),
        ({"strategy": "ucb1"}, ConfigError, "unknown strategy 'ucb1'"),
        ({"strategy": "best"}, ConfigError, "needs true values"),
        ({"budget": 5}, BudgetError, "below its minimum"),
        ({"budget": -1}, BudgetError, "non-negative integer"),
        ({"eval_steps": 0}, ConfigError, "eval_steps"),
        ({"behavior_value": None}, ConfigError, "behavior_value None"),
    ],
)
def test_bad_arguments_are_refused_in_one_line(kw, error, needle):
    with pytest.raises(error) as err:
        _small(**kw)
    assert needle in _one_line(err)


def test_strategy_config_must_be_the_strategys_own():
    from o2o_select.core.strategies import CoverConfig, OursConfig

    sel = _small(strategy="cover", config=CoverConfig(shortlist=2))
    assert sel.strategy.config.shortlist == 2
    with pytest.raises(ConfigError, match="takes config of type CoverConfig, got OursConfig"):
        _small(strategy="cover", config=OursConfig())


def test_journal_lines_are_the_journals_format(tmp_path):
    path = tmp_path / "s.jsonl"
    _drive(_small(storage=path, strategy="oe"))
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines[0]["event"] == "header" and lines[0]["selection"] == "o2o-selection/1"
    assert [e["event"] for e in lines[1:3]] == ["charge", "outcome"]

import json
import warnings

import numpy as np
import pytest
from scripted import ScriptedArena

from o2o_select.core.errors import O2OError
from o2o_select.core.journal import Journal
from o2o_select.core.strategies import FT, Ours, run_strategy

VALS = np.cumsum(np.random.default_rng(0).normal(0, 1, (4, 12)), axis=1)


class Killed(Exception):
    pass


class Dying(ScriptedArena):
    """Dies inside the ``die_at``-th hook call, after the ledger charged it."""

    def __init__(self, die_at, **kw):
        super().__init__(VALS, ope=[3, 1, 2, 0], budget=200, **kw)
        self.die_at = die_at

    def _tick(self):
        if len(self.calls) == self.die_at:
            raise Killed

    def perform_finetune(self, i):
        self._tick()
        super().perform_finetune(i)

    def perform_evaluate(self, i, j, steps):
        self._tick()
        return super().perform_evaluate(i, j, steps)


def run(arena, journal=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_strategy(Ours(), arena, seed=5, journal=journal)


def test_resume_after_kill_between_actions_matches_uninterrupted(tmp_path):
    ref = run(ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200))
    path = tmp_path / "journal.jsonl"
    # Kill the process *before* the 7th action's hook: the 7th charge is spent.
    with pytest.raises(Killed):
        run(Dying(6), Journal(path))
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert sum(e["event"] == "charge" for e in lines) == 7
    assert sum(e["event"] == "outcome" for e in lines) == 6
    arena = ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200)
    res = run(arena, Journal(path))
    # Outcomes 0-5 came from the journal: the arena did no work for them.
    # 3 iterations replayed, the killed one's 10 transitions lost: 6 fit in 130.
    assert len(arena.calls) == 2 * 6
    assert res.spent == 70 + 6 * 20
    # The killed action's transitions stay spent; the iteration it belonged to
    # is redone, so one iteration fewer fits into the budget.
    assert res.spent <= 200
    assert arena.ledger.spent == res.spent
    assert [h.candidate for h in res.history][:3] == [h.candidate for h in ref.history][:3]


def test_resume_of_a_finished_run_does_nothing(tmp_path):
    path = tmp_path / "j.jsonl"
    ref = run(ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200), Journal(path))
    arena = ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200)
    res = run(arena, Journal(path))
    assert arena.calls == []
    assert res.history == ref.history and res.spent == ref.spent == 200


def test_torn_last_line_is_ignored(tmp_path):
    path = tmp_path / "j.jsonl"
    run(ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200), Journal(path))
    text = path.read_text().splitlines()
    path.write_text("\n".join(text[:5]) + '\n{"event": "outc')
    j = Journal(path)
    assert len(j.charges) + len(j.outcomes) == 5
    assert path.read_text().endswith("}\n")


def test_diverging_strategy_is_refused(tmp_path):
    path = tmp_path / "j.jsonl"
    with pytest.raises(Killed):
        run(Dying(4), Journal(path))
    with pytest.raises(O2OError, match="resume diverged"):
        run_strategy(FT(), ScriptedArena(VALS, ope=[0, 1, 2, 3], budget=200), journal=Journal(path))


def test_journal_never_lets_total_exceed_budget(tmp_path):
    path = tmp_path / "j.jsonl"
    for die_at in (1, 3, 5, 7, 9):
        try:
            run(Dying(die_at), Journal(path))
        except Killed:
            pass
    arena = ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200)
    res = run(arena, Journal(path))
    assert Journal(path).spent == res.spent <= 200


STRATEGY_NAMES = ("ours", "ours-explore", "ours-repaired", "etc", "halving", "rucbe", "aops", "oe")
LONG = np.cumsum(np.random.default_rng(1).normal(0, 1, (4, 30)), axis=1)


class Probed(ScriptedArena):
    """A scripted arena whose candidates carry probe actions (A-OPS needs them)."""

    def __init__(self, **kw):
        from o2o_select.core.arena import CandidateInfo

        super().__init__(LONG, ope=[3, 1, 2, 0], **kw)
        self.candidates = [
            CandidateInfo(c.index, c.name, c.ope, probe_actions=(float(c.index), 1.0))
            for c in self.candidates
        ]


class DyingAt(Probed):
    def __init__(self, die_at, **kw):
        super().__init__(**kw)
        self.die_at = die_at

    def _tick(self):
        if len(self.calls) == self.die_at:
            raise Killed

    def perform_finetune(self, i):
        self._tick()
        super().perform_finetune(i)

    def perform_evaluate(self, i, j, steps):
        self._tick()
        return super().perform_evaluate(i, j, steps)


@pytest.mark.parametrize("name", STRATEGY_NAMES)
@pytest.mark.parametrize("budget", [200, 205])
def test_killed_inside_any_evaluation_resumes_to_a_result(tmp_path, name, budget):
    """Killed while an evaluation runs (its charge spent, no outcome), every
    strategy resumes to a result within budget -- the last affordable
    evaluation included, which used to be asked for again and refused."""
    from o2o_select.core.strategies import make_strategy

    def go(arena, journal=None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return run_strategy(make_strategy(name), arena, seed=5, journal=journal)

    ref = Probed(budget=budget)
    go(ref)
    evals = [k for k, (kind, _) in enumerate(ref.calls) if kind == "evaluate"]
    assert evals
    for k in evals:
        path = tmp_path / f"{k}.jsonl"
        with pytest.raises(Killed):
            go(DyingAt(k, budget=budget), Journal(path))
        res = go(Probed(budget=budget), Journal(path))
        assert res.spent <= budget
        assert Journal(path).spent == res.spent
        # and a second resume is a no-op that gives the same result
        again = go(Probed(budget=budget), Journal(path))
        assert (again.candidate, again.checkpoint, again.spent) == (
            res.candidate,
            res.checkpoint,
            res.spent,
        )


def _finished_journal(path, header=None):
    run(ScriptedArena(VALS, ope=[3, 1, 2, 0], budget=200), Journal(path, header, n_candidates=4))
    return path.read_text().splitlines()


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda ls: ls[:2] + ["[]"] + ls[3:], "not a JSON object"),
        (lambda ls: ls[:2] + ['"x"'] + ls[3:], "not a JSON object"),
        (lambda ls: ls[:2] + ['{"event": "outcome", "n": 1}'] + ls[3:], "outcome"),
        (lambda ls: ls[:2] + ['{"event": "charge", "n": 1}'] + ls[3:], "unknown kind"),
        (
            lambda ls: [ls[0]] + [ls[1].replace('"steps": 10', '"steps": -10')] + ls[2:],
            "not a positive integer",
        ),
        (
            lambda ls: [ls[0]] + [ls[1].replace('"steps": 10', '"steps": 0')] + ls[2:],
            "not a positive integer",
        ),
        (
            lambda ls: [ls[0]] + [ls[1].replace('"kind": "finetune"', '"kind": "free"')] + ls[2:],
            "unknown kind",
        ),
        (lambda ls: ls[:1] + ls[2:], "event number"),
        (
            lambda ls: ls[:2] + [ls[2].replace('"candidate": 0', '"candidate": 9')] + ls[3:],
            "candidate",
        ),
        (
            lambda ls: ls[:2] + [ls[2].replace('"checkpoint": 1', '"checkpoint": "a"')] + ls[3:],
            "does not parse",
        ),
        (lambda ls: ls[1:], "no header"),
        (lambda ls: [ls[0].replace('"budget": 200', '"budget": 400')] + ls[1:], "budget = 400"),
        (
            lambda ls: [ls[0].replace('"pool_sha256": "p"', '"pool_sha256": "q"')] + ls[1:],
            "pool_sha256",
        ),
    ],
)
def test_damaged_or_edited_journal_is_refused_with_one_line(tmp_path, mutate, needle):
    header = {"budget": 200, "config_sha256": "c", "pool_sha256": "p"}
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, header)
    assert json.loads(lines[0])["event"] == "header"
    path.write_text("\n".join(mutate(lines)) + "\n")
    with pytest.raises(O2OError, match=needle) as e:
        Journal(path, header, n_candidates=4)
    assert "\n" not in str(e.value)


def test_charges_past_the_budget_are_refused(tmp_path):
    header = {"budget": 200, "config_sha256": "c", "pool_sha256": "p"}
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, header)
    extra = dict(json.loads(lines[1]), n=len(lines) - 1)
    path.write_text("\n".join(lines + [json.dumps(extra)]) + "\n")
    with pytest.raises(O2OError, match="more than the budget 200"):
        Journal(path, header, n_candidates=4)

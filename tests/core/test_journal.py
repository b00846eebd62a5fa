import json
import warnings

import numpy as np
import pytest

from o2o_select.core.errors import O2OError
from o2o_select.core.journal import CHAIN_KEY, Journal, chain_hash
from o2o_select.core.strategies import FT, Ours, run_strategy
from o2o_select.testing import ScriptedArena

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
    # A forger who re-computes the chain: the checks behind the chain still hold.
    path.write_text("\n".join(rechain(mutate(lines))) + "\n")
    with pytest.raises(O2OError, match=needle) as e:
        Journal(path, header, n_candidates=4)
    assert "\n" not in str(e.value)


def rechain(lines):
    """The lines with their chain hashes re-computed (what a careful forger would do)."""
    out, prev = [], ""
    for line in lines:
        e = json.loads(line)
        if isinstance(e, dict):
            e[CHAIN_KEY] = prev = chain_hash(prev, e)
            line = json.dumps(e)
        out.append(line)
    return out


def test_charges_past_the_budget_are_refused(tmp_path):
    header = {"budget": 200, "config_sha256": "c", "pool_sha256": "p"}
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, header)
    extra = dict(json.loads(lines[1]), n=len(lines) - 1)
    path.write_text("\n".join(rechain(lines + [json.dumps(extra)])) + "\n")
    with pytest.raises(O2OError, match="more than the budget 200"):
        Journal(path, header, n_candidates=4)


HEADER = {"budget": 200, "config_sha256": "c", "pool_sha256": "p"}
NAMES = ["c0", "c1", "c2", "c3"]


def _open(path, header=HEADER):
    return Journal(path, header, names=NAMES, finetune_steps=10, eval_steps=10)


def _refuses(path, lines, needle):
    """Write ``lines`` as the journal; opening it is refused in one line matching ``needle``."""
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(O2OError, match=needle) as err:
        _open(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("field", ["estimate", "steps", "candidate", "checkpoint", "n"])
def test_any_edit_of_any_line_breaks_the_chain(tmp_path, field):
    """Issue 22.2: an edited estimate (or any field) used to change the pick silently."""
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    for k in range(1, len(lines)):
        e = json.loads(lines[k])
        target = e["outcome"] if e["event"] == "outcome" and field == "estimate" else e
        if field not in target or not isinstance(target[field], (int, float)):
            continue
        target[field] = 99999 if field == "estimate" else target[field] + 1
        path.write_text("\n".join([*lines[:k], json.dumps(e), *lines[k + 1 :]]) + "\n")
        with pytest.raises(O2OError, match=f"line {k + 1} does not match the chain") as err:
            _open(path)
        assert "\n" not in str(err.value)


def test_removed_or_reordered_lines_break_the_chain(tmp_path):
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    for bad in (lines[:3] + lines[5:], lines[:3] + [lines[4], lines[3]] + lines[5:]):
        _refuses(path, bad, "line 4 does not match the chain")


def test_a_journal_of_the_old_unchained_format_is_refused_in_one_line(tmp_path):
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    old = []
    for line in lines:
        e = json.loads(line)
        e.pop(CHAIN_KEY)
        if e["event"] == "header":
            e["format"] = "o2o-journal/1"
        old.append(json.dumps(e))
    _refuses(path, old, "format 'o2o-journal/1'.*new folder")


def test_a_fine_tuning_charge_below_its_nominal_cost_is_refused_even_rechained(tmp_path):
    """Issue 22.1: two FT charges edited from 200 to 1 let a resumed run overspend."""
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    cheap = [
        line.replace('"kind": "finetune", "steps": 10', '"kind": "finetune", "steps": 1')
        for line in lines
    ]
    assert cheap != lines
    _refuses(
        path,
        rechain(cheap),
        "line 2 charges 1 transitions for a fine-tuning iteration, which costs 10",
    )
    # without the nominal costs the forged journal would have been believed
    assert Journal(path, HEADER, n_candidates=4).spent < 200


def test_an_evaluation_charge_that_differs_from_its_outcome_is_refused(tmp_path):
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    k = next(i for i, line in enumerate(lines) if '"kind": "evaluate"' in line)
    forged = [*lines[:k], lines[k].replace('"steps": 10', '"steps": 3'), *lines[k + 1 :]]
    _refuses(
        path, rechain(forged), f"line {k + 1} charges 3 transitions for an action that costs 10"
    )


def test_an_outcome_must_complete_a_charge_of_its_own_candidate(tmp_path):
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    forged = [lines[0], lines[1].replace('"candidate": "c0"', '"candidate": "c1"'), *lines[2:]]
    _refuses(path, rechain(forged), "line 3 completes a charge for 'c1'")
    _refuses(path, rechain([lines[0], *lines[2:]]), "event number|no charge paid")


@pytest.mark.parametrize("depth", [900, 100_000])
def test_a_deeply_nested_line_is_refused_in_one_line(tmp_path, depth):
    """Issue 22.6: a deeply nested journal line must not end in RecursionError."""
    path = tmp_path / "j.jsonl"
    lines = _finished_journal(path, HEADER)
    deep = '{"event": "charge", "x": ' + "[" * depth + "]" * depth + "}"
    _refuses(path, [*lines[:2], deep, *lines[2:]], "line 3 ")

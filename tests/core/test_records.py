"""Typed history records serialise to the dictionaries the strategies used to build by hand."""

import dataclasses
import json
import warnings

import numpy as np
import pytest
from test_strategies import ours

from o2o_select.core.errors import ForecastFallbackWarning
from o2o_select.core.strategies import (
    FT,
    OE,
    STRATEGIES,
    ETCConfig,
    EvaluatedStep,
    ExploreThenCommit,
    FineTunedStep,
    HistoryStep,
    OursStep,
    TrackedStep,
    run_strategy,
    step_to_dict,
)
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.live_run import _history_entry
from o2o_select.experiments.replay import ReplaySpec, replay_bank
from o2o_select.testing import ScriptedArena

#: The keys, in order, that each kind of step had as a hand-built dictionary.
HEAD = ["iteration", "candidate", "index", "checkpoint", "estimate", "n_episodes", "sd", "source"]
KEYS = {
    EvaluatedStep: ["candidate", "index", "checkpoint", "estimate", "n_episodes", "sd", "spent"],
    FineTunedStep: ["candidate", "index", "checkpoint", "spent"],
    OursStep: [*HEAD, "max_ucb", "ucb", "fallback", "model", "queue", "spent"],
    TrackedStep: [*HEAD, "phase", "spent"],
}


def _sample(cls):
    """A record of ``cls`` with every field set (tuples where the field is a sequence)."""
    kw = {f.name: () if "tuple" in str(f.type) else 1 for f in dataclasses.fields(cls)}
    return cls(**kw)


@pytest.mark.parametrize("cls", list(KEYS))
def test_each_record_keeps_its_keys_and_order(cls):
    step = _sample(cls)
    assert isinstance(step, HistoryStep)
    assert list(step_to_dict(step)) == KEYS[cls]
    assert step.to_dict() == step_to_dict(step)
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.spent = 2


def test_sequences_come_out_as_lists():
    d = _sample(OursStep).to_dict()
    assert d["ucb"] == [] and type(d["ucb"]) is list and type(d["queue"]) is list


def test_histories_serialise_as_the_hand_built_dictionaries():
    vals = np.array([[5, 6, 7, 8], [9, 1, 1, 1], [2, 20, 30, 40]], dtype=float)
    r = run_strategy(OE(), ScriptedArena(vals, ope=[1, 0, 3], budget=31))
    assert [step_to_dict(h) for h in r.history][1] == {
        "candidate": "c0",
        "index": 0,
        "checkpoint": 0,
        "estimate": 5.0,
        "n_episodes": 1,
        "sd": None,
        "spent": 20,
    }
    r = run_strategy(FT(), ScriptedArena(vals, ope=[1, 0, 3], budget=35))
    assert [step_to_dict(h) for h in r.history] == [
        {"candidate": "c2", "index": 2, "checkpoint": j, "spent": 10 * j} for j in (1, 2, 3)
    ]

    arena = ScriptedArena(np.zeros((3, 5)), ope=[1, 9, 5], budget=80, behavior_value=0.0)
    hist = [step_to_dict(h) for h in run_strategy(ours([-1.0, -2.0, -3.0]), arena).history]
    assert hist[0] == {
        "iteration": 1,
        "candidate": "c1",
        "index": 1,
        "checkpoint": 1,
        "estimate": 0.0,
        "n_episodes": 1,
        "sd": None,
        "source": "eval",
        "max_ucb": -1.0,
        "ucb": [-1.0, -1.0, -1.0],
        "fallback": None,
        "model": None,  # the scripted forecast does not say
        "queue": ["c2", "c0", "c1"],
        "spent": 20,
    }
    assert (hist[3]["max_ucb"], hist[3]["ucb"], hist[3]["queue"]) == (None, [], ["c2", "c0"])

    arena = ScriptedArena([[5, 6, 7, 8, 9, 4], [1] * 6, [3] * 6], ope=[1, 9, 5], budget=100)
    s = ExploreThenCommit(ETCConfig(shortlist=0, explore_fraction=0.3, check_every=2, lcb=0.0))
    hist = [step_to_dict(h) for h in run_strategy(s, arena).history]
    assert hist[3] == {
        "iteration": 4,
        "candidate": "c0",
        "index": 0,
        "checkpoint": 1,
        "estimate": None,
        "n_episodes": 0,
        "sd": None,
        "source": "none",
        "phase": "commit",
        "spent": 40,
    }
    assert (hist[5]["estimate"], hist[5]["source"], hist[5]["spent"]) == (7.0, "eval", 60)


def test_every_strategy_on_a_synthetic_bank_writes_plain_json_records():
    bank = synth_bank(
        "SynthHopper-v0",
        "medium",
        seed=1,
        n_candidates=4,
        n_checkpoints=9,
        finetune_steps=1000,
        eval_steps=1000,
        episodes_per_checkpoint=8,
        episode_length=100,
    )
    names = tuple(s for s in STRATEGIES if s != "aops")  # no probe actions in a synthetic bank
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ForecastFallbackWarning)
        recs = replay_bank(bank, ReplaySpec(budgets=(6000,), seeds=(0,), strategies=names))
    kinds = {tuple(v) for v in KEYS.values()}
    seen = set()
    for rec in recs:
        r = rec.to_dict()
        assert json.loads(json.dumps(r["history"])) == r["history"]  # lists, not tuples
        for h in r["history"]:
            assert tuple(h) in kinds, r["strategy"]
            seen.add(tuple(h))
    assert seen == kinds


def test_live_report_entries_lead_with_the_shared_keys():
    ft = _history_entry(FineTunedStep("c0", 0, 1, 10))
    assert ft == {
        "candidate": "c0",
        "checkpoint": 1,
        "estimate": None,
        "max_ucb": None,
        "spent": 10,
        "index": 0,
    }
    assert list(ft) == ["candidate", "checkpoint", "estimate", "max_ucb", "spent", "index"]
    lead = ["candidate", "checkpoint", "estimate", "max_ucb", "spent"]
    rest = ["iteration", "index", "n_episodes", "sd", "source", "ucb", "fallback", "model", "queue"]
    assert list(_history_entry(_sample(OursStep))) == lead + rest

"""Explore-then-commit, successive halving and R-UCBE: hand-computed runs and index values."""

import math

import numpy as np
import pytest

from o2o_select.core.errors import BudgetError, O2OError
from o2o_select.core.strategies import (
    RECOMMENDED,
    RECOMMENDED_CONFIG,
    RUCBE,
    STRATEGIES,
    CoverConfig,
    CoverThenCommit,
    ETCConfig,
    ExploreThenCommit,
    HalvingConfig,
    RUCBEConfig,
    SuccessiveHalving,
    make_strategy,
    minimum_budget,
    run_strategy,
)
from o2o_select.core.strategies.adaptive import lower_bound, recent_mean, rucbe_index
from o2o_select.testing import ScriptedArena


def test_pure_helpers_by_hand():
    assert recent_mean([1.0, 2.0, 3.0, 10.0], 0.5) == 6.5  # last ceil(0.5 * 4) = 2
    assert recent_mean([4.0], 0.25) == 4.0  # at least one
    assert lower_bound(10.0, 4.0, 4, 1.5) == 10.0 - 1.5 * 4.0 / 2
    assert lower_bound(10.0, None, 4, 1.5) == 10.0
    # n = 4, h = 2, t = 7: slopes (4-1)/2, (7-2)/2; mu = mean(4 + 4*1.5, 7 + 3*2.5) = 12.25;
    # beta = sigma * (7 - 4 + 2 - 1) * sqrt(a / 8) = 4 * 0.5 = 2 with sigma = 1, a = 2.
    assert rucbe_index(
        [1.0, 2.0, 4.0, 7.0], future=3, window=0.5, sigma=1.0, a=2.0
    ) == pytest.approx(14.25)
    assert rucbe_index([1.0], future=3, window=0.5, sigma=1.0, a=2.0) == math.inf


def test_etc_explores_commits_checks_and_keeps_the_best_checkpoint():
    # OPE order c1, c2, c0; pretrained values c0 5, c1 1, c2 3 -> commit c0.
    vals = [[5, 6, 7, 8, 9, 4], [1] * 6, [3] * 6]
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=100)
    s = ExploreThenCommit(ETCConfig(shortlist=0, explore_fraction=0.3, check_every=2, lcb=0.0))
    res = run_strategy(s, arena)
    assert arena.calls == [
        ("evaluate", 1),
        ("evaluate", 2),
        ("evaluate", 0),
        ("finetune", 0),
        ("finetune", 0),
        ("evaluate", 0),
        ("finetune", 0),
        ("finetune", 0),
        ("finetune", 0),
        ("evaluate", 0),
    ]
    assert res.spent == 100
    # The final checkpoint collapsed (4); the check at j = 2 (7) is deployed instead.
    assert (res.candidate, res.checkpoint, res.estimate) == (0, 2, 7.0)


def test_halving_drops_the_worst_by_recent_train_returns():
    vals = np.zeros((4, 9))
    vals[3, 7] = 42.0
    arena = ScriptedArena(vals, ope=[4, 3, 2, 1], budget=130)
    for i, r in enumerate([1.0, 5.0, 3.0, 4.0]):
        arena.train[(i, 1)] = (r,)
    arena.train.update({(1, 2): (2.0,), (1, 3): (2.0,), (3, 2): (6.0,), (3, 3): (6.0,)})
    for j in range(4, 8):
        arena.train[(3, j)] = (7.0,)
    s = SuccessiveHalving(
        HalvingConfig(shortlist=4, monitor="train", window=1.0, keep=0.5, lcb=0.0)
    )
    res = run_strategy(s, arena)
    ft = [i for kind, i in arena.calls if kind == "finetune"]
    # phase 0: one iteration each; keep c1 (5), c3 (4); phase 1: two each;
    # c3 (mean 5.3) beats c1 (3)
    assert ft == [0, 1, 2, 3, 1, 3, 1, 3, 3, 3, 3, 3]
    assert arena.calls[-1] == ("evaluate", 3)  # the final greedy evaluation, from the reserve
    assert (res.candidate, res.checkpoint, res.estimate, res.spent) == (3, 7, 42.0, 130)


def test_rucbe_tries_each_arm_then_follows_the_index():
    # Evaluation monitoring; c0 rises steeply, c1 is flat.
    vals = [[0, 1, 2, 3, 4, 5, 6, 7], [0, 3, 3, 3, 3, 3, 3, 3]]
    arena = ScriptedArena(vals, ope=[1, 2], budget=20 * 8 + 10)
    s = RUCBE(RUCBEConfig(shortlist=0, monitor="eval", window=0.5, exploration=0.0, lcb=0.0))
    res = run_strategy(s, arena)
    ft = [i for kind, i in arena.calls if kind == "finetune"]
    assert ft[:4] == [1, 1, 0, 0]  # OPE order; each arm needs 2 observations (h = 1)
    # After 4 iterations 3 more are affordable: c0 extrapolates to 2 + 3 * 1 = 5 > c1's flat 3.
    assert ft[4:] == [0, 0, 0, 0]
    assert (res.candidate, res.checkpoint, res.estimate) == (0, 6, 6.0) and res.spent == 160


def test_cover_evaluates_everyone_once_then_commits_or_splits_like_oe():
    # OPE order c1, c2, c0 (c0 ranked last, best pretrained): covering finds it.
    vals = [[5, 6, 7, 8, 9, 4], [1] * 6, [3] * 6]
    # 3 evaluations (30) + min_commit 2 iterations (20) + final evaluation (10) = 60 <= 80: commit.
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=80)
    res = run_strategy(CoverThenCommit(CoverConfig(min_commit=2, check_every=2, lcb=0.0)), arena)
    assert arena.calls == [
        ("evaluate", 1),
        ("evaluate", 2),
        ("evaluate", 0),
        ("finetune", 0),
        ("finetune", 0),
        ("evaluate", 0),
        ("finetune", 0),
        ("evaluate", 0),
    ]
    assert res.spent == 80 and (res.candidate, res.checkpoint, res.estimate) == (0, 3, 8.0)
    # 59 < 60: OE's split, floor(59 / 3) = 19 transitions each, nothing fine-tuned.
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=59)
    res = run_strategy(CoverThenCommit(CoverConfig(min_commit=2, lcb=0.0)), arena)
    assert arena.calls == [("evaluate", 1), ("evaluate", 2), ("evaluate", 0)]
    assert [c.steps for c in arena.ledger.charges] == [19, 19, 19]
    assert res.spent == 57 and (res.candidate, res.checkpoint, res.estimate) == (0, 0, 5.0)
    # a shortlist covers only the best OPE candidates
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=80)
    res = run_strategy(
        CoverThenCommit(CoverConfig(shortlist=2, min_commit=1, check_every=0, lcb=0.0)), arena
    )
    assert arena.calls[:2] == [("evaluate", 1), ("evaluate", 2)] and res.candidate == 2
    assert CoverThenCommit.minimum_budget(10, 10, 3) == 3
    with pytest.raises(O2OError, match="min_commit"):
        CoverConfig(min_commit=0)


@pytest.mark.parametrize(
    ("cls", "cfg"),
    [
        (ExploreThenCommit, ETCConfig()),
        (SuccessiveHalving, HalvingConfig()),
        (RUCBE, RUCBEConfig()),
        (CoverThenCommit, CoverConfig()),
    ],
)
def test_budget_below_minimum_is_refused_before_spending(cls, cfg):
    need = cls.minimum_budget(10, 10, 3)
    arena = ScriptedArena(np.zeros((3, 3)), ope=[1, 2, 3], budget=need - 1)
    with pytest.raises(
        BudgetError, match=f"strategy '{cls.name}': budget {need - 1} is below its minimum"
    ):
        run_strategy(cls(cfg), arena)
    assert arena.ledger.spent == 0


@pytest.mark.parametrize(
    "bad", [dict(explore_fraction=0.0), dict(shortlist=-1), dict(lcb=float("nan"))]
)
def test_bad_etc_settings(bad):
    with pytest.raises(O2OError):
        ETCConfig(**bad)


def test_bad_halving_and_rucbe_settings():
    with pytest.raises(O2OError, match="monitor"):
        HalvingConfig(monitor="greedy")
    with pytest.raises(O2OError, match="keep"):
        HalvingConfig(keep=1.0)
    with pytest.raises(O2OError, match="window"):
        RUCBEConfig(window=0.0)


def test_recommended_alias():
    s = make_strategy("recommended")
    assert type(s) is STRATEGIES[RECOMMENDED]
    if RECOMMENDED_CONFIG is not None:
        # Built with the recommended settings (cover keeps them as .cover, beside the
        # explore-then-commit config it derives): the same state as built by hand.
        def state(x):
            return {k: v for k, v in vars(x).items() if k != "rng"}  # generators differ by id

        assert state(s) == state(make_strategy(RECOMMENDED, config=RECOMMENDED_CONFIG))
        assert state(s) != state(make_strategy(RECOMMENDED))
    assert minimum_budget("recommended", 10, 10, 4) == STRATEGIES[RECOMMENDED].minimum_budget(
        10, 10, 4
    )
    with pytest.raises(O2OError, match="unknown strategy 'nope'"):
        minimum_budget("nope", 10, 10, 4)


def test_aops_shares_evaluations_across_similar_policies():
    from o2o_select.core.strategies.aops import gp_posterior

    feats = np.array([[0.0, 0.0], [0.0, 0.01], [5.0, 5.0], [5.0, 5.01]])
    mean, sd = gp_posterior(feats, [2, 0], [0.0, 10.0])
    assert mean[1] > 5.0 > mean[3]  # c1 acts like c0 (10), c3 like c2 (0)
    m1, s1 = gp_posterior(feats, [2], [3.0])  # one observation: flat mean, certain only there
    assert np.all(m1 == 3.0) and s1[2] == 0.0 and np.all(s1[[0, 1, 3]] > 0)


def test_aops_run_and_refusal_without_probes():
    from o2o_select.core.arena import CandidateInfo
    from o2o_select.core.strategies import AOPS, AOPSConfig

    vals = [list(range(10, 18)), list(range(10, 18)), [0] * 8, [0] * 8]
    arena = ScriptedArena(vals, ope=[3, 1, 4, 2], budget=100)
    with pytest.raises(O2OError, match="strategy 'aops' needs each candidate's probe_actions"):
        run_strategy(AOPS(), arena)
    feats = [(0.0, 0.0), (0.0, 0.01), (5.0, 5.0), (5.0, 5.01)]
    arena = ScriptedArena(vals, ope=[3, 1, 4, 2], budget=100)
    arena.candidates = [
        CandidateInfo(c.index, c.name, c.ope, probe_actions=f)
        for c, f in zip(arena.candidates, feats, strict=True)
    ]
    res = run_strategy(AOPS(AOPSConfig(explore_fraction=0.2, check_every=0, lcb=0.0)), arena)
    # two evaluations: the best OPE (c2: 0), then GP-UCB's pick among the untried (OPE order: c0);
    # the posterior then favours c0 and its look-alike c1 over c2 and c3; 7 iterations and a
    # final check.
    assert arena.calls[:2] == [("evaluate", 2), ("evaluate", 0)]
    assert (
        res.candidate in (0, 1) and res.checkpoint == 7 and res.estimate == 17 and res.spent == 100
    )


def test_etc_evaluations_are_never_shorter_than_eval_steps():
    # 16 candidates, budget 200, explore 25 % = 50 transitions: 5 evaluations of 10, the
    # 5 best OPE candidates -- not 16 evaluations of 3 transitions.
    vals = np.zeros((16, 20))
    arena = ScriptedArena(vals, ope=list(range(16)), budget=200)
    run_strategy(
        ExploreThenCommit(ETCConfig(shortlist=0, explore_fraction=0.25, check_every=0)), arena
    )
    explored = [i for kind, i in arena.calls[:5]]
    assert explored == [15, 14, 13, 12, 11] and arena.calls[5] == ("finetune", 15)
    assert all(c.steps >= 10 for c in arena.ledger.charges if c.kind == "evaluate")

import heapq
import warnings

import numpy as np
import pytest

from o2o_select.core.errors import BudgetError, BudgetExceededError, O2OError
from o2o_select.core.forecast import Forecaster, UCBForecast
from o2o_select.core.strategies import (
    FT,
    OE,
    OPE,
    Best,
    FineTune,
    Ours,
    OursConfig,
    OursExplore,
    make_strategy,
    queue_key,
    run_strategy,
)
from o2o_select.testing import ScriptedArena


class StubForecaster(Forecaster):
    """Returns a scripted max-UCB per call and records the series it saw."""

    def __init__(self, bounds):
        object.__setattr__(self, "_bounds", list(bounds))
        object.__setattr__(self, "seen", [])

    def ucb(self, series, horizon, rng, pseudo=0):
        self.seen.append((list(series), horizon))
        b = self._bounds.pop(0)
        return UCBForecast(np.full(horizon, b), b)


def ours(bounds, t=5):
    return Ours(OursConfig(pseudo_observations=t, forecaster=StubForecaster(bounds)))


def test_queue_key_orders_value_then_rank():
    h = [queue_key(5.0, 2, 2), queue_key(5.0, 0, 3), queue_key(6.0, 4, 4), queue_key(5.0, 1, 1)]
    heapq.heapify(h)
    order = [heapq.heappop(h) for _ in range(4)]
    assert order == [
        queue_key(6.0, 4, 4),
        queue_key(5.0, 0, 3),
        queue_key(5.0, 1, 1),
        queue_key(5.0, 2, 2),
    ]


def test_first_pop_is_best_ope_and_fine_tuned_wins_ties_at_vb():
    # OPE ranks: c1 (9) > c2 (5) > c0 (1).  v_B = 0.
    vals = np.zeros((3, 5))
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=60, behavior_value=0.0)
    s = ours([0.0, 0.0, 0.0])  # every max-UCB equals v_B
    res = run_strategy(s, arena)
    # c1 popped first; pushed back with rank 0 at max-UCB == v_B beats pretrained ones
    assert [h.candidate for h in res.history] == ["c1", "c1", "c1"]
    assert res.spent == 60


def test_switches_when_max_ucb_drops_below_vb_and_follows_ope_rank():
    vals = np.zeros((3, 5))
    arena = ScriptedArena(vals, ope=[1, 9, 5], budget=80, behavior_value=0.0)
    s = ours([-1.0, -2.0, -3.0])  # every fine-tuned policy looks worse than v_B
    res = run_strategy(s, arena)
    assert [h.candidate for h in res.history] == ["c1", "c2", "c0", "c1"]
    # the queue after iteration 1: c2, c0 pretrained (ranks 2, 3) then c1 (-1)
    assert res.history[0].queue == ("c2", "c0", "c1")


def test_fine_tuned_ties_broken_by_ope_rank():
    vals = np.zeros((2, 5))
    arena = ScriptedArena(vals, ope=[1, 2], budget=60, behavior_value=0.0)
    s = ours([5.0, 5.0, 5.0])  # c1 then c0? no: c1 at 5 beats pretrained c0 at 0
    res = run_strategy(s, arena)
    assert [h.candidate for h in res.history] == ["c1", "c1", "c1"]


def test_pseudo_observations_and_horizon():
    vals = np.array([[0, 3, 4, 5, 6]], dtype=float)
    arena = ScriptedArena(vals, ope=[0], budget=60, behavior_value=7.0)  # 3 iterations
    s = ours([1.0, 1.0], t=5)
    run_strategy(s, arena)
    seen = s.config.forecaster.seen
    assert seen[0] == ([7.0] * 5 + [3.0], 2)  # horizon = iterations left
    assert seen[1] == ([7.0] * 5 + [3.0, 4.0], 1)
    assert len(seen) == 2  # no forecast with no iteration left


def test_returns_best_estimated_policy_in_pi():
    vals = np.array([[0, 3, 9, 2, 1], [0, 5, 1, 1, 1]], dtype=float)
    arena = ScriptedArena(vals, ope=[2, 1], budget=80, behavior_value=0.0)
    s = ours([10.0, 10.0, -5.0, 0.0])
    res = run_strategy(s, arena)
    # c0 ft twice (3, 9), then third: 2 -> max-UCB -5 -> c1 pretrained (0) next: 5
    assert [(h.candidate, h.checkpoint) for h in res.history] == [
        ("c0", 1),
        ("c0", 2),
        ("c0", 3),
        ("c1", 1),
    ]
    assert (res.name, res.checkpoint, res.estimate) == ("c0", 2, 9.0)


def test_real_forecaster_deterministic_under_seed():
    rng = np.random.default_rng(0)
    vals = np.cumsum(rng.normal(0, 1, (4, 12)), axis=1)

    def go(seed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = ScriptedArena(vals, ope=[3, 1, 2, 0], budget=200, behavior_value=0.0)
            return run_strategy(Ours(), a, seed=seed)

    r1, r2 = go(1), go(1)
    assert r1.history == r2.history and r1.checkpoint == r2.checkpoint


def test_baselines():
    vals = np.array([[5, 6, 7, 8], [9, 1, 1, 1], [2, 20, 30, 40]], dtype=float)
    mk = lambda b: ScriptedArena(vals, ope=[1, 0, 3], budget=b)  # noqa: E731
    r = run_strategy(OPE(), mk(30))
    assert (r.name, r.checkpoint, r.spent) == ("c2", 0, 0)
    r = run_strategy(Best(), mk(30))
    assert (r.name, r.checkpoint, r.spent) == ("c1", 0, 0)
    a = mk(31)
    r = run_strategy(OE(), a)  # 31 // 3 = 10 transitions each
    assert (r.name, r.estimate, r.spent) == ("c1", 9.0, 30)
    assert [h.candidate for h in r.history] == ["c2", "c0", "c1"]
    r = run_strategy(FT(), mk(35))  # 3 fine-tuning iterations of 10
    assert (r.name, r.checkpoint, r.spent) == ("c2", 3, 30)


def test_best_needs_oracle():
    class Live(ScriptedArena):
        has_oracle = False

    with pytest.raises(O2OError, match="curve bank"):
        run_strategy(Best(), Live(np.zeros((1, 2)), [0], 10))


def test_make_strategy_unknown():
    with pytest.raises(O2OError, match="unknown strategy"):
        make_strategy("ucb1")


def test_ledger_refuses_a_rogue_strategy():
    class Greedy(FT):
        def ask(self, remaining):
            self._remaining = remaining
            return FineTune(self.candidate)  # ignores the budget

    a = ScriptedArena(np.zeros((1, 10)), [0], budget=25)
    with pytest.raises(BudgetExceededError):
        run_strategy(Greedy(), a)
    assert a.ledger.spent == 20 and a.calls.count(("finetune", 0)) == 2


def test_budget_below_one_iteration_is_refused_before_spending():
    # Strategy.start refuses a budget below minimum_budget (as the API, replay and run
    # configs did before it); Algorithm 1 at its minimum still runs one iteration.
    a = ScriptedArena(np.zeros((2, 3)), [0, 1], budget=19)
    with pytest.raises(BudgetError, match=r"^strategy 'ours': budget 19 is below its minimum 20"):
        run_strategy(Ours(), a)
    assert a.ledger.spent == 0 and a.calls == []
    r = run_strategy(Ours(), ScriptedArena(np.zeros((2, 3)), [0, 1], budget=20))
    assert (r.candidate, r.checkpoint, r.spent) == (1, 1, 20)


def test_ours_explore_uses_training_episodes_and_buys_evaluation_only_when_needed():
    vals = np.array([[0, 3, 4, 5, 6]], dtype=float)
    arena = ScriptedArena(vals, ope=[0], budget=40, behavior_value=0.0)
    arena.train[(0, 1)] = (1.0, 3.0)  # mean 2
    arena.train[(0, 3)] = (7.0,)  # checkpoint 2 completed no exploration episode
    s = OursExplore(OursConfig(forecaster=StubForecaster([9.0, 9.0, 9.0])))
    res = run_strategy(s, arena)
    assert arena.calls == [("finetune", 0), ("finetune", 0), ("evaluate", 0), ("finetune", 0)]
    assert [(h.checkpoint, h.estimate, h.source) for h in res.history] == [
        (1, 2.0, "train"),
        (2, 4.0, "eval"),
        (3, 7.0, "train"),
    ]
    assert res.spent == 40 and (res.checkpoint, res.estimate) == (3, 7.0)
    # horizons count fine-tuning iterations only: 40 - 10 = 30 -> 3, then 40-30 = 10 -> 1
    assert [h for _, h in s.config.forecaster.seen] == [3, 1]


def test_deployments_count_runs_of_one_candidate():
    from o2o_select.core.strategies import FineTunedStep, deployments

    hist = [FineTunedStep(c, 0, 1, 10) for c in ("a", "a", "b", "a", "a", "c")]
    assert deployments(hist) == 4
    assert deployments([]) == 0


def test_ours_repaired_priors_from_ope_and_capped_ucb():
    from o2o_select.core.strategies import OursRepaired, RepairedConfig

    vals = np.zeros((3, 5))
    arena = ScriptedArena(vals, ope=[1, 9, 8], budget=40, behavior_value=0.0)
    # No random value known: the scale s is |v_B| = 0 -> 1.  Priors v_B + 1.0 * z * s with
    # z = (ope - 6) / sd(ope): c1 0.84, c2 0.56, c0 -1.40.
    cfg = RepairedConfig(
        pseudo_observations=2, prior_scale=1.0, clip=0.25, forecaster=StubForecaster([100.0, 100.0])
    )
    s = OursRepaired(cfg)
    res = run_strategy(s, arena)
    z = (np.array([1, 9, 8]) - 6) / np.std([1, 9, 8])
    assert s.series[0] == pytest.approx([z[0]] * 2)
    # c1 goes first; its forecast UCB of 100 is capped at best (0) + 0.25 * s = 0.25, below
    # c2's prior 0.56, so the second iteration switches to c2 (the paper's version would not).
    assert [h.candidate for h in res.history] == ["c1", "c2"]
    assert res.history[0].max_ucb == 0.25 and res.spent == 40


def test_each_strategy_declares_its_budget_shortfall_in_one_line():
    """The registry answers for every strategy: its minimum and the one-line refusal."""
    from o2o_select.core.strategies import STRATEGIES

    for name, cls in STRATEGIES.items():
        need = cls.minimum_budget(100, 50, 4)
        assert cls.budget_shortfall(need, 100, 50, 4, label=name) is None
        if need > 0:
            msg = cls.budget_shortfall(need - 1, 100, 50, 4, label=name)
            assert msg is not None and "\n" not in msg, name
            assert repr(name) in msg or f"'{name} (" in msg, msg
    assert STRATEGIES["ours"].budget_shortfall(149, 100, 50, 4) == (
        "strategy 'ours': budget 149 is below its minimum 150, smaller than one iteration "
        "(100 fine-tuning + 50 evaluation transitions)"
    )
    assert STRATEGIES["oe"].budget_shortfall(3, 100, 50, 4) == (
        "strategy 'oe': budget 3 is below its minimum 4: it cannot be split over 4 candidates"
    )
    assert (
        STRATEGIES["recommended"]
        .budget_shortfall(1, 100, 50, 4, label="recommended")
        .startswith(f"strategy 'recommended ({STRATEGIES['recommended'].name})': budget 1")
    )
    assert {n for n, c in STRATEGIES.items() if c.takes_forecast_config} >= {"ours", "ours-explore"}
    assert not STRATEGIES["ours-repaired"].takes_forecast_config


# -- issue 25: a first pick far below v_B gives way (the paper's forecaster, no stub) -------------
def _first_pick_far_below_vb(unfittable):
    """OPE ranks c0 first, but c0's first fine-tuned estimate is 7 against v_B = 76; c1 and c2
    improve on v_B.  Budget: 4 iterations of 10 + 10 transitions."""
    vals = np.array(
        [
            [6.0, 7.0, 7.5, 8.0, 8.5],  # the OPE pick: far below v_B
            [70.0, 80.0, 85.0, 90.0, 95.0],
            [60.0, 78.0, 79.0, 80.0, 81.0],
        ]
    )
    arena = ScriptedArena(vals, ope=[9, 5, 1], budget=80, behavior_value=76.0)
    cfg = OursConfig(forecaster=Forecaster(unfittable=unfittable))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_strategy(Ours(cfg), arena, np.random.default_rng(0))


def test_default_switches_away_from_a_first_pick_far_below_vb():
    """Hand-computed: after c0's first estimate (7) the series (76 x 5, 7) is unfittable, the
    default UCB is 7 < v_B = 76, so the untried c1 (queued at v_B, OPE rank 2) is popped next;
    c1's 80 > 76 keeps c1 (UCB 80, then the fitted model)."""
    assert OursConfig().forecaster.unfittable == "last"
    res = _first_pick_far_below_vb("last")
    h = res.history
    assert [s.candidate for s in h[:2]] == ["c0", "c1"]
    assert h[0].max_ucb == 7.0 and h[0].model == "last"
    assert h[1].max_ucb == 80.0 and h[1].model == "last"
    assert h[0].queue[:2] == ("c1", "c2")  # both untried (v_B) ahead of c0 (7)
    assert res.name != "c0"


@pytest.mark.parametrize(
    ("mode", "model"), [("last", "last"), ("random-walk", "random-walk"), ("ladder", "last")]
)
def test_every_declared_mode_lets_a_first_pick_far_below_vb_go(mode, model):
    """Hand-computed for each mode outside legacy: c0's series (76 x 5, 7) has no real
    difference, so random-walk's spread is 0 (UCB 7); ladder's AR(2)-const and AR(1)-const
    regressors on five equal lags are collinear with the constant, so it ends at 7 too.
    7 < v_B = 76: c1 (untried, queued at v_B, OPE rank 2) is popped next."""
    h = _first_pick_far_below_vb(mode).history
    assert [s.candidate for s in h[:2]] == ["c0", "c1"]
    assert h[0].max_ucb == 7.0 and h[0].ucb == (7.0,) * 3 and h[0].model == model
    assert "too few points for ar2-arch1 (6)" in h[0].fallback
    if mode == "ladder":
        assert "ar1-const: collinear AR regressors" in h[0].fallback
    assert "c0" not in [s.candidate for s in h[1:]]  # never fine-tuned again


def test_legacy_keeps_a_first_pick_far_below_vb():
    """The old bound: the pseudo-observation jump (76 -> 7) makes c0's max-UCB
    7 + 1.645 * 30.8 * sqrt(3) = 94.9 > v_B, so c0 is fine-tuned again."""
    h = _first_pick_far_below_vb("legacy").history
    assert [s.candidate for s in h[:2]] == ["c0", "c0"]
    assert h[0].max_ucb == pytest.approx(
        7.0 + 1.6448536 * np.std([0, 0, 0, 0, -69.0], ddof=1) * np.sqrt(3)
    )
    assert h[0].model == "random-walk"

"""Property: no strategy, on any valid bank and budget, ever exceeds the budget."""

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from o2o_select.core.bank import BankArena, BankCandidate, BankCheckpoint, CurveBank, Episodes
from o2o_select.core.errors import BudgetError
from o2o_select.core.forecast import Forecaster
from o2o_select.core.ledger import BudgetLedger
from o2o_select.core.strategies import (
    STRATEGIES,
    OursConfig,
    RepairedConfig,
    make_strategy,
    minimum_budget,
    run_strategy,
)


@st.composite
def banks_and_budgets(draw):
    k = draw(st.integers(1, 5))
    ft = draw(st.integers(1, 50))
    ev = draw(st.integers(1, 50))
    budget = draw(st.integers(0, 600))
    n_ckpt = budget // ft + 1 + draw(st.integers(0, 2))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    cands = []
    for i in range(k):
        ckpts = []
        for j in range(n_ckpt):
            m = int(rng.integers(1, 4))
            t = int(rng.integers(0, 3))  # 0: a fine-tuning iteration that completed no episode
            train = (
                Episodes(rng.normal(0, 10, t), rng.integers(1, 40, t))
                if j and rng.random() < 0.7
                else None
            )
            ckpts.append(
                BankCheckpoint(
                    eval=Episodes(rng.normal(0, 10, m), rng.integers(1, 40, m)), train=train
                )
            )
        cands.append(
            BankCandidate(
                name=f"c{i}",
                algo="X",
                hparams={},
                ope=float(rng.normal()),
                checkpoints=ckpts,
                extra={"probe_actions": rng.normal(size=(3, 2)).tolist()},
            )
        )
    bank = CurveBank(
        env="E",
        dataset="d",
        seed=0,
        finetune_steps=ft,
        eval_steps=ev,
        behavior_value=float(rng.normal()),
        random_value=-100.0,
        candidates=cands,
        extra={},
        path=None,
    )
    return bank, budget, seed


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(banks_and_budgets(), st.sampled_from(sorted(STRATEGIES)))
def test_budget_never_exceeded(bb, name):
    bank, budget, seed = bb
    fast = Forecaster(simulations=20)
    kw: dict = {"config": OursConfig(forecaster=fast)} if name in ("ours", "ours-explore") else {}
    if name == "ours-repaired":
        kw = {"config": RepairedConfig(forecaster=fast)}
    arena = BankArena(bank, BudgetLedger(budget), np.random.default_rng(seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = run_strategy(make_strategy(name, **kw), arena, seed)
        except BudgetError:
            # Only a budget below the strategy's declared minimum is refused, before spending.
            assert budget < minimum_budget(
                name, bank.finetune_steps, bank.eval_steps, len(bank.candidates)
            )
            assert arena.ledger.spent == 0
            return
    assert res.spent == arena.ledger.spent <= budget
    assert sum(c.steps for c in arena.ledger.charges) == res.spent
    assert 0 <= res.checkpoint < bank.n_checkpoints

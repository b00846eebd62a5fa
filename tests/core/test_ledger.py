import pytest

from o2o_select.core.errors import BudgetError, BudgetExceededError
from o2o_select.core.ledger import BudgetLedger


def test_charges_accumulate_and_record():
    led = BudgetLedger(100)
    led.charge("finetune", 40, "a", 1)
    led.charge("evaluate", 60, "a", 1)
    assert led.spent == 100 and led.remaining == 0
    assert [c.spent_after for c in led.charges] == [40, 100]
    assert led.to_dict()["charges"][0]["candidate"] == "a"


def test_refuses_before_spending():
    led = BudgetLedger(50, spent=30)
    with pytest.raises(BudgetExceededError, match="only 20 of 50 left"):
        led.charge("finetune", 21)
    assert led.spent == 30 and led.charges == []
    assert led.can_afford(20) and not led.can_afford(21)


@pytest.mark.parametrize("steps", [0, -1, 1.5, True])
def test_rejects_non_positive_or_non_int(steps):
    with pytest.raises(BudgetError):
        BudgetLedger(10).charge("evaluate", steps)


def test_rejects_unknown_kind_and_bad_limits():
    with pytest.raises(BudgetError, match="unknown charge kind"):
        BudgetLedger(10).charge("explore", 1)
    with pytest.raises(BudgetError):
        BudgetLedger(-1)
    with pytest.raises(BudgetError):
        BudgetLedger(10, spent=11)

"""Leave-one-env-out selection of strategy settings, on hand-made score tables."""

import pytest

from o2o_select.core.errors import O2OError
from o2o_select.experiments import strategy_cv as cv


def test_grids_are_valid_and_labelled():
    v = cv.variants()
    assert len(v) == sum(len(g) for g in cv.GRIDS.values())
    name, cfg = v["halving/shortlist=4,monitor=train,window=0.5,lcb=1.0"]
    assert name == "halving" and cfg.shortlist == 4 and cfg.monitor == "train"
    assert (
        cv.config_of("etc/shortlist=0,explore_fraction=0.25,check_every=4,lcb=0.0")[1]["lcb"] == 0.0
    )


def test_leave_one_env_out_by_hand(monkeypatch):
    # Two settings of one family, three banks over two envs.  Setting a wins on env A,
    # b on env B: held-out A uses the setting best on B (b), held-out B uses a.
    monkeypatch.setattr(cv, "GRIDS", {"fam": {"fam/a": ("etc", None), "fam/b": ("etc", None)}})
    scores = {
        "fam/a": {"a1": 90.0, "a2": 80.0, "b1": 10.0},
        "fam/b": {"a1": 50.0, "a2": 40.0, "b1": 30.0},
        "oe": {"a1": 60.0, "a2": 60.0, "b1": 20.0},
    }
    bank_env = {"a1": "A", "a2": "A", "b1": "B"}
    out = cv.leave_one_env_out(scores, bank_env)
    assert out["fam"]["chosen"] == {"A": "fam/b", "B": "fam/a"}
    assert out["fam"]["per_env"] == {"A": 45.0, "B": 10.0}
    assert out["fam"]["cv"] == 27.5  # mean over held-out envs
    assert out["oe"]["per_env"] == {"A": 60.0, "B": 20.0} and out["oe"]["cv"] == 40.0
    assert out["auto"]["chosen"] == out["fam"]["chosen"]  # one family: auto chooses the same
    # Fitted on everything, env-balanced: a = (85 + 10) / 2 = 47.5 beats b = (45 + 30) / 2 = 37.5.
    assert cv.fit_all(scores, bank_env, "fam") == "fam/a"


def test_leave_one_env_out_needs_two_envs():
    with pytest.raises(O2OError, match="at least 2 envs"):
        cv.leave_one_env_out({"oe": {"a": 1.0}}, {"a": "A"})


def test_auto_may_choose_a_baseline(monkeypatch):
    """The meta-procedure chooses among the baselines too: where plain OE is best on the
    training envs, it is what auto deploys on the held-out one."""
    monkeypatch.setattr(cv, "GRIDS", {"fam": {"fam/a": ("etc", None)}})
    scores = {
        "fam/a": {"a1": 50.0, "b1": 30.0},
        "oe": {"a1": 70.0, "b1": 20.0},
        "ft": {"a1": 10.0, "b1": 40.0},
    }
    bank_env = {"a1": "A", "b1": "B"}
    out = cv.leave_one_env_out(scores, bank_env)
    # held out A: trained on B (fam 30, oe 20, ft 40) -> ft, scores 10; held out B: oe (70) -> 20
    assert out["auto"]["chosen"] == {"A": "ft", "B": "oe"}
    assert out["auto"]["per_env"] == {"A": 10.0, "B": 20.0} and out["auto"]["cv"] == 15.0
    assert out["fam"]["chosen"] == {"A": "fam/a", "B": "fam/a"}
    # fitted on both: oe (70 + 20) / 2 = 45 beats fam (50 + 30) / 2 = 40 and ft 25
    assert cv.fit_all(scores, bank_env, "auto") == "oe"
    assert cv.config_of("oe") == ("oe", {})

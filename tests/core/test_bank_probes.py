"""The optional probe_states / probe_actions rules, checked against the format's own checker."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
from tests.core.test_bank import dump, load_checker, make_dict

from o2o_select.core.bank import bank_from_dict, bank_to_dict, validate_bank


def with_probes() -> dict[str, Any]:
    d = make_dict()
    d["probe_states"] = [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    for c in d["candidates"]:
        c["probe_actions"] = [[0.1], [-0.2]]
    return d


PROBE_CASES = [
    (
        "actions-without-states",
        lambda d: d.pop("probe_states"),
        "candidate 0: probe_actions without probe_states",
    ),
    ("states-empty", lambda d: d.update(probe_states=[]), "probe_states must be a non-empty list"),
    (
        "states-ragged",
        lambda d: d["probe_states"][1].pop(),
        "probe_states[1] has length 2, probe_states[0] has 3",
    ),
    (
        "states-nan",
        lambda d: d["probe_states"][0].__setitem__(0, float("nan")),
        "probe_states[0] is not a non-empty list of finite numbers",
    ),
    (
        "states-too-many",
        lambda d: d.update(probe_states=[[0.0]] * 1025),
        "probe_states has 1025 states, at most 1024",
    ),
    (
        "actions-count",
        lambda d: d["candidates"][1]["probe_actions"].pop(),
        "candidate 1: 1 probe_actions for 2 probe_states",
    ),
    (
        "actions-width",
        lambda d: d["candidates"][1].update(probe_actions=[[0.0, 1.0], [1.0, 2.0]]),
        "candidate 1: probe_actions of length 2, others 1",
    ),
    (
        "actions-bool",
        lambda d: d["candidates"][0]["probe_actions"][0].__setitem__(0, True),
        "candidate 0: probe_actions[0] is not a non-empty list of finite numbers",
    ),
]


def test_probes_valid_and_kept_on_round_trip(
    tmp_path: Path, shared_checker_or_none: Path | None
) -> None:
    d = with_probes()
    p = dump(d, tmp_path / "ok.json")
    assert validate_bank(d, p) == []
    if shared_checker_or_none is not None:  # the format's own checker, where it is here
        assert list(load_checker(shared_checker_or_none).problems(str(p))) == []
    back = bank_to_dict(bank_from_dict(copy.deepcopy(d), p))
    assert back["probe_states"] == d["probe_states"]
    assert [c["probe_actions"] for c in back["candidates"]] == [
        c["probe_actions"] for c in d["candidates"]
    ]


@pytest.mark.parametrize(
    ("mutate", "fragment"), [c[1:] for c in PROBE_CASES], ids=[c[0] for c in PROBE_CASES]
)
def test_probe_rule_matches_checker(
    tmp_path: Path, mutate: Any, fragment: str, shared_checker_or_none: Path | None
) -> None:
    d = with_probes()
    mutate(d)
    p = dump(d, tmp_path / "bad.json")
    ours = validate_bank(d, p)
    assert any(fragment in m for m in ours), ours
    if shared_checker_or_none is not None:  # same verdict and wording as the format's checker
        assert ours == list(load_checker(shared_checker_or_none).problems(str(p)))

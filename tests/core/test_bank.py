"""Curve banks: validation rules, file round trips, budget rule, scores, replay arena."""

from __future__ import annotations

import copy
import gzip
import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from o2o_select.core.arena import Arena
from o2o_select.core.bank import (
    FORMAT,
    BankArena,
    BankCandidate,
    BankCheckpoint,
    CurveBank,
    Episodes,
    bank_from_dict,
    bank_to_dict,
    load_bank,
    normalised_score,
    validate_bank,
    write_bank,
)
from o2o_select.core.errors import BankError, BudgetError, BudgetExceededError
from o2o_select.core.ledger import BudgetLedger


def make_dict() -> dict[str, Any]:
    """A small valid bank: 2 candidates x 3 checkpoints, finetune_steps 100."""
    return {
        "format": FORMAT,
        "env": "TestEnv-v0",
        "dataset": "medium",
        "seed": 3,
        "finetune_steps": 100,
        "eval_steps": 1000,
        "behavior_value": 5.0,
        "random_value": 1.0,
        "provenance": {"tool": "hand", "note": [1, 2]},
        "candidates": [
            {
                "name": "A",
                "algo": "IQL",
                "hparams": {"batch_size": 256},
                "ope": 2.0,
                "color": "red",
                "checkpoints": [
                    {"returns": [2.0, 4.0], "lengths": [1000, 500], "tag": "pre"},
                    {
                        "returns": [6.0],
                        "lengths": [1000],
                        "train": {"returns": [], "lengths": [], "why": "empty is fine"},
                    },
                    {
                        "returns": [3.0, 3.0, 3.0],
                        "lengths": [10, 20, 30],
                        "train": {"returns": [1.5], "lengths": [7]},
                    },
                ],
            },
            {
                "name": "B",
                "algo": "CalQL",
                "hparams": {},
                "ope": 5,
                "checkpoints": [
                    {"returns": [5.0], "lengths": [1000]},
                    {"returns": [4.0], "lengths": [1000]},
                    {"returns": [9.0, 11.0], "lengths": [1000, 1000]},
                ],
            },
        ],
    }


def load_checker(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location("validate_bank_checker", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def dump(obj: Any, path: Path) -> Path:
    if str(path).endswith(".gz"):
        path.write_bytes(gzip.compress(json.dumps(obj).encode()))
    else:
        path.write_text(json.dumps(obj))
    return path


def ck(d: dict[str, Any], i: int, j: int) -> dict[str, Any]:
    return d["candidates"][i]["checkpoints"][j]


# (id, mutation, expected fragment, candidate label or None, checkpoint label or None)
CASES: list[tuple[str, Any, str, str | None, str | None]] = [
    ("format", lambda d: d.update(format="o2o-curve-bank/0"), "format is", None, None),
    ("format-missing", lambda d: d.pop("format"), "format is None", None, None),
    (
        "finetune-zero",
        lambda d: d.update(finetune_steps=0),
        "finetune_steps must be a positive integer",
        None,
        None,
    ),
    (
        "finetune-bool",
        lambda d: d.update(finetune_steps=True),
        "finetune_steps must be a positive integer",
        None,
        None,
    ),
    (
        "finetune-float",
        lambda d: d.update(finetune_steps=100.0),
        "finetune_steps must be a positive integer",
        None,
        None,
    ),
    (
        "eval-neg",
        lambda d: d.update(eval_steps=-5),
        "eval_steps must be a positive integer",
        None,
        None,
    ),
    (
        "behavior-nan",
        lambda d: d.update(behavior_value=float("nan")),
        "behavior_value must be a finite number",
        None,
        None,
    ),
    (
        "random-str",
        lambda d: d.update(random_value="1"),
        "random_value must be a finite number",
        None,
        None,
    ),
    (
        "random-bool",
        lambda d: d.update(random_value=False),
        "random_value must be a finite number",
        None,
        None,
    ),
    (
        "cands-empty",
        lambda d: d.update(candidates=[]),
        "candidates must be a non-empty list",
        None,
        None,
    ),
    (
        "cands-dict",
        lambda d: d.update(candidates={"A": 1}),
        "candidates must be a non-empty list",
        None,
        None,
    ),
    (
        "cand-not-obj",
        lambda d: d["candidates"].__setitem__(1, [1]),
        "not an object",
        "candidate 1 (?)",
        None,
    ),
    (
        "name-empty",
        lambda d: d["candidates"][1].update(name=""),
        "name must be a non-empty string",
        "candidate 1 ()",
        None,
    ),
    (
        "name-missing",
        lambda d: d["candidates"][1].pop("name"),
        "name must be a non-empty string",
        "candidate 1 (?)",
        None,
    ),
    (
        "ope-inf",
        lambda d: d["candidates"][1].update(ope=float("inf")),
        "ope must be a finite number",
        "candidate 1 (B)",
        None,
    ),
    (
        "ope-missing",
        lambda d: d["candidates"][0].pop("ope"),
        "ope must be a finite number",
        "candidate 0 (A)",
        None,
    ),
    (
        "estimates-not-obj",
        lambda d: d["candidates"][1].update(estimates=[1.0]),
        "estimates must be an object of name -> number",
        "candidate 1 (B)",
        None,
    ),
    (
        "estimates-bad-name",
        lambda d: d["candidates"][0].update(estimates={"fqe 10k": 1.0}),
        "estimates: bad name 'fqe 10k'",
        "candidate 0 (A)",
        None,
    ),
    (
        "estimates-long-name",
        lambda d: d["candidates"][0].update(estimates={"f" * 65: 1.0}),
        "estimates: bad name 'fffff",
        "candidate 0 (A)",
        None,
    ),
    (
        "estimates-str",
        lambda d: d["candidates"][1].update(estimates={"critic": "650"}),
        "estimates['critic'] must be a finite number, got '650'",
        "candidate 1 (B)",
        None,
    ),
    (
        "estimates-nan",
        lambda d: d["candidates"][1].update(estimates={"fqe-ens.mean": 1.0, "x": float("nan")}),
        "estimates['x'] must be a finite number, got nan",
        "candidate 1 (B)",
        None,
    ),
    (
        "ckpts-empty",
        lambda d: d["candidates"][1].update(checkpoints=[]),
        "checkpoints must be a non-empty list",
        "candidate 1 (B)",
        None,
    ),
    (
        "ckpts-count",
        lambda d: d["candidates"][1]["checkpoints"].pop(),
        "has 2 checkpoints, candidate 0 has 3",
        "candidate 1 (B)",
        None,
    ),
    (
        "ckpt-no-episodes",
        lambda d: ck(d, 1, 2).update(returns=[], lengths=[]),
        "no episodes",
        "candidate 1 (B)",
        "checkpoint 2",
    ),
    (
        "ckpt-mismatch",
        lambda d: ck(d, 0, 2).update(lengths=[10, 20]),
        "3 returns but 2 lengths",
        "candidate 0 (A)",
        "checkpoint 2",
    ),
    (
        "ckpt-returns-missing",
        lambda d: ck(d, 1, 1).pop("returns"),
        "returns and lengths must be lists",
        "candidate 1 (B)",
        "checkpoint 1",
    ),
    (
        "ckpt-returns-nan",
        lambda d: ck(d, 0, 0)["returns"].__setitem__(1, float("nan")),
        "returns[1] = nan is not a finite number",
        "candidate 0 (A)",
        "checkpoint 0",
    ),
    (
        "ckpt-returns-str",
        lambda d: ck(d, 0, 0)["returns"].__setitem__(0, "2"),
        "returns[0] = '2' is not a finite number",
        "candidate 0 (A)",
        "checkpoint 0",
    ),
    (
        "ckpt-length-zero",
        lambda d: ck(d, 1, 2)["lengths"].__setitem__(1, 0),
        "lengths[1] = 0 is not a positive integer",
        "candidate 1 (B)",
        "checkpoint 2",
    ),
    (
        "ckpt-length-float",
        lambda d: ck(d, 1, 2)["lengths"].__setitem__(0, 1000.0),
        "lengths[0] = 1000.0 is not a positive integer",
        "candidate 1 (B)",
        "checkpoint 2",
    ),
    (
        "ckpt-length-bool",
        lambda d: ck(d, 1, 2)["lengths"].__setitem__(0, True),
        "lengths[0] = True is not a positive integer",
        "candidate 1 (B)",
        "checkpoint 2",
    ),
    (
        "train-at-0",
        lambda d: ck(d, 1, 0).update(train={"returns": [1.0], "lengths": [5]}),
        "train is only allowed for j >= 1",
        "candidate 1 (B)",
        "checkpoint 0 train",
    ),
    (
        "train-not-obj",
        lambda d: ck(d, 0, 1).update(train=[1.0]),
        "not an object",
        "candidate 0 (A)",
        "checkpoint 1 train",
    ),
    (
        "train-mismatch",
        lambda d: ck(d, 0, 2)["train"].update(lengths=[]),
        "1 returns but 0 lengths",
        "candidate 0 (A)",
        "checkpoint 2 train",
    ),
    (
        "train-length-neg",
        lambda d: ck(d, 0, 2)["train"].update(lengths=[-7]),
        "lengths[0] = -7 is not a positive integer",
        "candidate 0 (A)",
        "checkpoint 2 train",
    ),
    (
        "train-returns-inf",
        lambda d: ck(d, 0, 2)["train"].update(returns=[float("-inf")]),
        "returns[0] = -inf is not a finite number",
        "candidate 0 (A)",
        "checkpoint 2 train",
    ),
]


@pytest.fixture(scope="module")
def checker(shared_checker_or_none: Path | None) -> Any:
    """The contract's checker as a module; ``None`` without ``../shared`` (the package's
    own rules are then tested alone)."""
    return None if shared_checker_or_none is None else load_checker(shared_checker_or_none)


def test_valid_bank_has_no_problems(tmp_path: Path, checker: Any) -> None:
    p = dump(make_dict(), tmp_path / "ok.json")
    assert validate_bank(make_dict(), p) == []
    assert checker is None or list(checker.problems(str(p))) == []


@pytest.mark.parametrize(
    ("mutate", "fragment", "cand", "ckpt"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_each_rule_is_enforced(
    tmp_path: Path, checker: Any, mutate: Any, fragment: str, cand: str | None, ckpt: str | None
) -> None:
    d = make_dict()
    mutate(d)
    path = dump(d, tmp_path / "bad.json")
    with pytest.raises(BankError) as e:
        load_bank(path)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert fragment in msg
    if cand is not None:
        assert cand in msg
    if ckpt is not None:
        assert f"{cand} {ckpt}:" in msg
    # Same verdict and wording as the independent checker, where it is here.
    if checker is not None:
        assert validate_bank(d, str(path)) == list(checker.problems(str(path)))


def test_several_problems_are_counted(tmp_path: Path) -> None:
    d = make_dict()
    d["eval_steps"] = 0
    ck(d, 0, 1)["returns"] = [float("nan")]
    d["candidates"][1]["ope"] = None
    path = dump(d, tmp_path / "bad.json")
    assert len(validate_bank(d, path)) == 3
    with pytest.raises(BankError, match=r"eval_steps .* \(and 2 more\)$"):
        load_bank(path)


def test_checkpoint_not_an_object(tmp_path: Path) -> None:
    d = make_dict()
    d["candidates"][0]["checkpoints"][1] = 7
    with pytest.raises(BankError, match=r"candidate 0 \(A\) checkpoint 1: not an object"):
        bank_from_dict(d, tmp_path / "x.json")


def test_top_level_not_an_object(tmp_path: Path) -> None:
    with pytest.raises(BankError, match="not a JSON object"):
        load_bank(dump([1, 2], tmp_path / "list.json"))


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(BankError, match=r"missing\.json: cannot read: no such file"):
        load_bank(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text('{"format": ')
    with pytest.raises(BankError, match=r"broken\.json: cannot read: not valid JSON"):
        load_bank(tmp_path / "broken.json")
    (tmp_path / "plain.json.gz").write_text(json.dumps(make_dict()))
    with pytest.raises(BankError, match=r"plain\.json\.gz: cannot read: not a valid gzip file"):
        load_bank(tmp_path / "plain.json.gz")
    (tmp_path / "zipped.json").write_bytes(gzip.compress(b"{}"))
    with pytest.raises(BankError, match=r"zipped\.json: .*gzip-compressed; name it \*\.json\.gz"):
        load_bank(tmp_path / "zipped.json")
    (tmp_path / "latin.json").write_bytes(b'{"env": "\xff"}')
    with pytest.raises(BankError, match="not UTF-8"):
        load_bank(tmp_path / "latin.json")


def test_load_reads_the_fields(tmp_path: Path) -> None:
    b = load_bank(dump(make_dict(), tmp_path / "b.json.gz"))
    assert (b.env, b.dataset, b.seed, b.path) == (
        "TestEnv-v0",
        "medium",
        3,
        str(tmp_path / "b.json.gz"),
    )
    assert (b.n_candidates, b.n_checkpoints) == (2, 3)
    assert b.candidates[0].algo == "IQL" and b.candidates[1].ope == 5.0
    c0 = b.candidates[0].checkpoints
    assert c0[0].train is None and len(c0[1].train or []) == 0
    assert c0[2].train is not None and c0[2].train.lengths.tolist() == [7]
    assert c0[0].eval.lengths.dtype == np.int64
    np.testing.assert_allclose(b.values(), [[3.0, 6.0, 3.0], [5.0, 4.0, 10.0]])
    assert b.true_value(1, 2) == 10.0 and c0[0].value == 3.0
    assert b.extra == {"provenance": {"tool": "hand", "note": [1, 2]}}
    assert b.candidates[0].extra == {"color": "red"}
    assert c0[0].extra == {"tag": "pre"}
    assert c0[1].train is not None and c0[1].train.extra == {"why": "empty is fine"}


@pytest.mark.parametrize("name", ["bank.json", "bank.json.gz"])
def test_round_trip_keeps_everything(tmp_path: Path, name: str) -> None:
    src = dump(make_dict(), tmp_path / f"src-{name}")
    out = write_bank(load_bank(src), tmp_path / name)
    raw = out.read_bytes()
    assert (raw[:2] == b"\x1f\x8b") == name.endswith(".gz")
    reread = json.loads(gzip.decompress(raw) if name.endswith(".gz") else raw)
    expected = make_dict()
    expected["candidates"][1]["ope"] = 5.0  # numbers are read as floats
    assert reread == expected
    assert bank_to_dict(load_bank(out)) == bank_to_dict(load_bank(src))
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write left no temporary file


def test_odd_optional_fields_survive(tmp_path: Path) -> None:
    d = make_dict()
    d["seed"] = "s-3"
    d["candidates"][0]["hparams"] = ["not", "a", "dict"]
    del d["candidates"][1]["algo"]
    b = bank_from_dict(d, "x.json")
    assert b.seed is None and b.candidates[0].hparams == {} and b.candidates[1].algo == ""
    back = bank_to_dict(b)
    assert back["seed"] == "s-3"
    assert back["candidates"][0]["hparams"] == ["not", "a", "dict"]


def test_written_files_pass_the_checker(tmp_path: Path, shared_checker: Path) -> None:
    b = bank_from_dict(make_dict())
    b.candidates[0].hparams["lr"] = np.float32(0.5)  # numpy scalars are written as numbers
    b.extra["seed_seq"] = np.arange(3)
    paths = [write_bank(b, tmp_path / "a.json"), write_bank(b, tmp_path / "a.json.gz")]
    r = subprocess.run(
        [sys.executable, str(shared_checker), *map(str, paths), "--budget", "200"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    r = subprocess.run(
        [sys.executable, str(shared_checker), str(paths[0]), "--budget", "300"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and "budget 300 needs 4 checkpoints, the bank has 3" in r.stderr


def test_write_refuses_an_invalid_bank(tmp_path: Path) -> None:
    b = bank_from_dict(make_dict())
    b.candidates[1].checkpoints.pop()
    with pytest.raises(BankError, match=r"candidate 1 \(B\): has 2 checkpoints"):
        write_bank(b, tmp_path / "x.json")
    b = bank_from_dict(make_dict())
    b.candidates[0].checkpoints[0] = BankCheckpoint(Episodes(np.array([np.nan]), np.array([3])))
    with pytest.raises(BankError, match=r"candidate 0 \(A\) checkpoint 0: returns\[0\] = nan"):
        write_bank(b, tmp_path / "x.json")
    b = bank_from_dict(make_dict())
    b.extra["bad"] = object()
    with pytest.raises(BankError, match="cannot write"):
        write_bank(b, tmp_path / "x.json")
    assert not list(tmp_path.iterdir())


def test_episodes_reject_fractional_lengths() -> None:
    with pytest.raises(BankError, match="integers"):
        Episodes(np.array([1.0]), np.array([2.5]))


# -- budget rule, oracle, scores ------------------------------------------------
def test_check_budget_rule() -> None:
    b = bank_from_dict(make_dict(), "b.json")  # J = 3, finetune_steps = 100
    assert b.max_iterations(299) == 2 and b.max_iterations(99) == 0
    for ok in (0, 99, 100, 299):
        b.check_budget(ok)
    with pytest.raises(
        BankError, match=r"^b\.json: budget 300 needs 4 checkpoints, the bank has 3$"
    ):
        b.check_budget(300)
    with pytest.raises(BudgetError):
        b.check_budget(-1)
    with pytest.raises(BankError):
        b.oracle_value(1000)


def test_oracle_and_normalised_score() -> None:
    b = bank_from_dict(make_dict(), "b.json")  # values [[3, 6, 3], [5, 4, 10]], random 1
    assert b.oracle_value(99) == 5.0  # j <= 0
    assert b.oracle_value(100) == 6.0  # j <= 1
    assert b.oracle(299) == (1, 2, 10.0)
    assert b.normalised_score(3.0, 100) == pytest.approx(40.0)  # 100 * (3 - 1) / (6 - 1)
    assert b.normalised_score(10.0, 250) == pytest.approx(100.0)
    assert b.normalised_score(0.0, 250) == pytest.approx(-100.0 / 9.0)


def test_normalised_score_function() -> None:
    assert normalised_score(512.3, 18.2, 1018.2) == pytest.approx(49.41)
    assert normalised_score(-10.0, -30.0, 70.0) == pytest.approx(20.0)
    with pytest.raises(BankError, match="degenerate"):
        normalised_score(1.0, 5.0, 5.0)
    with pytest.raises(BankError, match="degenerate"):
        normalised_score(1.0, 5.0, 4.0)


def test_degenerate_normaliser_names_the_file() -> None:
    d = make_dict()
    d["random_value"] = 5.0
    with pytest.raises(BankError, match=r"^b\.json: the normaliser is degenerate"):
        bank_from_dict(d, "b.json").normalised_score(5.0, 0)


# -- replay arena -----------------------------------------------------------------
L = 149_999  # the largest budget the 3-checkpoint replay banks below allow


def replay_bank(lengths: list[int], finetune_steps: int = 50_000) -> CurveBank:
    returns = np.arange(1.0, len(lengths) + 1.0)
    ckpts = [BankCheckpoint(Episodes(returns + 10.0 * j, np.array(lengths))) for j in range(3)]
    cand = BankCandidate("X", "IQL", {"batch_size": 256}, 0.5, ckpts)
    other = BankCandidate("Y", "AWAC", {}, 0.7, copy.deepcopy(ckpts))
    return CurveBank("E", "D", 0, finetune_steps, 1000, 2.0, 0.0, [cand, other])


def test_arena_basics() -> None:
    a = BankArena(replay_bank([600, 600, 600]), BudgetLedger(L), np.random.default_rng(0))
    assert isinstance(a, Arena) and a.has_oracle
    assert a.candidates[1].name == "Y" and a.candidates[1].ope == 0.7
    assert a.candidates[0].algo == "IQL" and a.candidates[0].hparams == {"batch_size": 256}
    assert (a.behavior_value, a.finetune_steps, a.eval_steps) == (2.0, 50_000, 1000)
    assert a.true_value(0, 2) == pytest.approx(22.0)
    assert a.finetune(0) == 1 and a.finetune(0) == 2
    assert a.checkpoint(0) == 2 and a.checkpoint(1) == 0
    assert a.ledger.spent == 100_000


@pytest.mark.parametrize(
    ("lengths", "steps", "n"),
    [
        ([600, 600, 600], 1000, 2),  # 600 < 1000 <= 1200
        ([600, 600, 600], 600, 1),
        ([600, 600, 600], 1200, 2),
        ([600, 600, 600], 1201, 3),
        ([600, 600, 600], 5000, 3),  # episodes run out: all of them
        ([1000, 1000], 1, 1),  # always at least one
    ],
)
def test_replay_evaluation_rule(lengths: list[int], steps: int, n: int) -> None:
    bank = replay_bank(lengths)
    a = BankArena(bank, BudgetLedger(L), np.random.default_rng(7))
    a.finetune(0)
    ev = a.evaluate(0, steps)
    order = np.random.default_rng(7).permutation(len(lengths))
    expected = bank.candidates[0].checkpoints[1].eval.returns[order[:n]].mean()
    assert (ev.candidate, ev.checkpoint, ev.n_episodes, ev.steps) == (0, 1, n, steps)
    assert ev.estimate == pytest.approx(expected)
    assert a.ledger.spent == 50_000 + steps  # nominal transitions, whatever was drawn


def test_replay_uneven_lengths_exact_draw() -> None:
    bank = replay_bank([100, 900, 300, 50])
    a = BankArena(bank, BudgetLedger(L), 3)
    order = np.random.default_rng(3).permutation(4)
    reached = np.cumsum(np.array([100, 900, 300, 50])[order])
    n = int(np.argmax(reached >= 400)) + 1 if reached[-1] >= 400 else 4
    ev = a.evaluate(1, 400)
    assert ev.n_episodes == n
    assert ev.estimate == pytest.approx(np.arange(1.0, 5.0)[order[:n]].mean())


def test_replay_draws_vary_and_default_steps() -> None:
    a = BankArena(replay_bank([600] * 5), BudgetLedger(L), 0)
    estimates = {a.evaluate(0, 1000).estimate for _ in range(20)}
    assert len(estimates) > 1
    assert a.evaluate(0).steps == 1000 and a.evaluate(0).n_episodes == 2


def test_arena_rejects_short_bank_and_overspending() -> None:
    with pytest.raises(BankError, match="budget 150000 needs 4 checkpoints, the bank has 3"):
        BankArena(replay_bank([10]), BudgetLedger(150_000), 0)
    a = BankArena(replay_bank([10]), BudgetLedger(60_000), 0)
    a.finetune(0)
    with pytest.raises(BudgetExceededError):
        a.finetune(1)


def test_finetune_past_the_last_checkpoint() -> None:
    a = BankArena(replay_bank([10]), BudgetLedger(L), 0)
    a._checkpoint[0] = 2  # as if the bank had been exhausted
    with pytest.raises(BankError, match=r"candidate 0 \(X\) checkpoint 3: not recorded"):
        a.perform_finetune(0)


def test_replay_evaluation_reports_sd_of_the_drawn_episodes():
    import numpy as np

    from o2o_select.core.bank import BankArena, BankCandidate, BankCheckpoint, CurveBank, Episodes
    from o2o_select.core.ledger import BudgetLedger

    ck = BankCheckpoint(Episodes([1.0, 3.0, 7.0], [600, 600, 600]))
    bank = CurveBank(
        env="E",
        dataset="d",
        seed=0,
        finetune_steps=1000,
        eval_steps=1000,
        behavior_value=0.0,
        random_value=-1.0,
        candidates=[BankCandidate("c", "X", {}, 0.0, [ck, ck])],
    )
    ev = BankArena(bank, BudgetLedger(1000), np.random.default_rng(0)).evaluate(0)
    assert ev.n_episodes == 2  # 600 + 600 >= 1000
    drawn = {1.0, 3.0, 7.0}
    pairs = [(a, b) for a in drawn for b in drawn if a < b and (a + b) / 2 == ev.estimate]
    assert len(pairs) == 1 and ev.sd == abs(pairs[0][1] - pairs[0][0]) / 2


def test_valid_estimates_pass(tmp_path: Path, checker: Any) -> None:
    d = make_dict()
    d["candidates"][0]["estimates"] = {"fqe-10k": 1.0, "critic": -3, "a.b_C9": 0.0}
    d["candidates"][1]["estimates"] = {}
    p = dump(d, tmp_path / "est.json")
    assert validate_bank(d, p) == []
    assert checker is None or list(checker.problems(str(p))) == []

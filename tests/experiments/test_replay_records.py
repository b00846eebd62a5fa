"""Replay records are frozen dataclasses whose JSON form is the files' (issue 24, item 2)."""

import dataclasses
import gzip
import json
from pathlib import Path

import pytest

from o2o_select.core.bank import write_bank
from o2o_select.core.errors import O2OError
from o2o_select.core.jsonutil import dumps_strict
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.records import (
    ReplayRecord,
    Selection,
    records_from_json,
    records_to_json,
)
from o2o_select.experiments.replay import ReplaySpec, replay, replay_runs

ROOT = Path(__file__).resolve().parents[2]
#: Cache files: gzipped ``json.dumps({"banks": {key: {"path", "records", "wall_s"}}})``.
CACHES = (
    "benchmarks/suite-small/replays.json.gz",  # a report's kept replays (with ranking keys)
    "benchmarks/results/strategy-cv/records-all.json.gz",  # the strategy CV's replays
)
#: Record lists: (file, how it was written).
LISTS = (
    ("benchmarks/results/first-fits/records.json.gz", "compact"),  # slim: 9 keys
    ("benchmarks/results/strategy-cv/records-cv.json", "compact"),  # with tier and setting
    ("benchmarks/results/strategy-cv/compare-high/records.json", "strict"),  # a records.json
    ("benchmarks/results/gate-check/records.json", "strict"),
)


def _text(path: Path) -> str:
    raw = path.read_bytes()
    return (gzip.decompress(raw) if path.suffix == ".gz" else raw).decode()


@pytest.mark.parametrize("name", CACHES)
def test_committed_replay_caches_round_trip_byte_identically(name):
    text = _text(ROOT / name)
    doc = json.loads(text)
    out = {}
    n = 0
    for key, e in doc["banks"].items():
        recs = records_from_json(e["records"], f"{name}: {key}")
        assert all(isinstance(r, ReplayRecord) for r in recs)
        n += len(recs)
        out[key] = {**e, "records": records_to_json(recs)}
    assert n > 1000
    assert json.dumps({"banks": out}) == text  # what replay._write_cache writes


@pytest.mark.parametrize(("name", "how"), LISTS)
def test_committed_record_files_round_trip_byte_identically(name, how):
    text = _text(ROOT / name)
    recs = records_from_json(json.loads(text), name)
    back = records_to_json(recs)
    if how == "strict":  # compare's records.json
        assert dumps_strict(back, indent=1) == text
    else:
        assert json.dumps(back) == text.removesuffix("\n")


def test_the_strategy_cvs_records_carry_tier_and_setting():
    text = _text(ROOT / "benchmarks/results/strategy-cv/records-cv.json")
    recs = records_from_json(json.loads(text), "records-cv.json")
    assert {r.tier for r in recs} == {"low", "high"}
    cv = [r for r in recs if r.strategy.endswith("-cv")]
    assert cv and all(r.setting for r in cv)
    assert all(r.setting is None for r in recs if not r.strategy.endswith("-cv"))


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("bank") / "SynthHopper-v0-medium-s0.json.gz"
    write_bank(synth_bank(n_candidates=4, n_checkpoints=9, episodes_per_checkpoint=5), p)
    return str(p)


def test_replay_records_are_frozen_and_their_json_is_replays(bank_path):
    spec = ReplaySpec(budgets=(40_000,), seeds=(0, 1), strategies=("ope", "oe", "ours"))
    recs = replay_runs([bank_path], spec, workers=1)
    assert len(recs) == 6 and all(isinstance(r, ReplayRecord) for r in recs)
    r = next(r for r in recs if r.strategy == "ours")
    assert isinstance(r.selected, Selection) and r.spent is not None and r.spent <= r.budget
    assert r.history and r.ranking == "ope" and r.bank == Path(bank_path).name
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.score = 1.0  # type: ignore[misc]
    assert records_to_json(recs) == replay([bank_path], spec, workers=1)
    # the JSON form reads back to equal records, and writes the same JSON again
    back = records_from_json(json.loads(json.dumps(records_to_json(recs))))
    assert back == recs
    assert list(recs[0].to_dict()) == [
        "bank", "env", "dataset", "bank_seed", "strategy", "seed", "budget", "score", "value",
        "oracle_value", "estimate", "selected", "spent", "ranking", "ranking_rho",
        "deployments", "history",
    ]  # fmt: skip
    ope = next(r for r in recs if r.strategy == "ope")
    assert ope.estimate is None and "estimate" in ope.to_dict()  # written as null


def test_a_slim_record_writes_only_its_keys():
    d = {"bank": "b", "env": "E", "dataset": "d", "strategy": "oe", "seed": 0, "budget": 8,
         "score": 3}  # fmt: skip
    r = ReplayRecord.from_dict(d)
    assert r.to_dict() == d and isinstance(r.to_dict()["score"], int)  # kept as parsed
    assert ReplayRecord.from_dict({**d, "tier": "low"}).to_dict() == {**d, "tier": "low"}
    with_sweep = dataclasses.replace(r, iterations=4)
    assert list(with_sweep.to_dict())[-1] == "iterations"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"score": float("nan")}, "f.json: record 0: score must be a finite number"),
        ({"score": True}, "score must be a finite number"),
        ({"bank": ""}, "bank must be a non-empty string"),
        ({"seed": 1.5}, "budget and seed must be integers"),
        ({"estimate": 1.0}, "estimate without selected"),
        ({"ranking_rho": 0.5}, "ranking_rho without ranking"),
        ({"selected": {"candidate": "c"}}, "selected must be an object"),
        ({"spent": "10"}, "spent must be an integer, got '10'"),
        ({"value": "x"}, "value must be a number"),
        ({"tier": 3}, "tier must be a non-empty string"),
        ({"history": {"a": 1}}, "history must be a list of objects"),
    ],
)
def test_a_malformed_record_is_one_line_naming_the_field(change, message):
    d = {"bank": "b", "env": "E", "dataset": "d", "strategy": "oe", "seed": 0, "budget": 8,
         "score": 3.0, **change}  # fmt: skip
    with pytest.raises(O2OError, match=message) as e:
        records_from_json([d], "f.json")
    assert "\n" not in str(e.value)


def test_records_from_json_refuses_what_is_not_a_list_of_records():
    with pytest.raises(O2OError, match="x.json: expected a non-empty JSON list"):
        records_from_json({"bank": "b"}, "x.json")
    with pytest.raises(O2OError, match="x.json: expected a non-empty JSON list"):
        records_from_json([], "x.json")
    with pytest.raises(O2OError, match="x.json: record 1 is not an object"):
        d = {"bank": "b", "env": "E", "dataset": "d", "strategy": "oe", "seed": 0, "budget": 8,
             "score": 3.0}  # fmt: skip
        records_from_json([d, 7], "x.json")

import dataclasses
from pathlib import Path

import pytest

from o2o_select.core.bank import write_bank
from o2o_select.core.errors import BankError, BudgetError, O2OError
from o2o_select.core.strategies import OursConfig
from o2o_select.core.synth import synth_bank
from o2o_select.experiments.replay import ReplaySpec, replay, replay_runs

KEYS = {
    "bank",
    "env",
    "dataset",
    "strategy",
    "seed",
    "score",
    "value",
    "selected",
    "spent",
    "budget",
    "history",
}


@pytest.fixture(scope="module")
def banks(tmp_path_factory):
    d = tmp_path_factory.mktemp("banks")
    out = []
    for ds in ("random", "medium-expert"):
        p = d / f"SynthHopper-v0-{ds}-s0.json.gz"
        write_bank(
            synth_bank(dataset=ds, n_candidates=6, n_checkpoints=9, episodes_per_checkpoint=20), p
        )
        out.append(str(p))
    return out


def test_records_are_flat_complete_and_within_budget(banks):
    spec = ReplaySpec(budgets=(40_000, 80_000), seeds=(0, 1))
    recs = replay(banks, spec, workers=2)
    assert len(recs) == 2 * 2 * 5 * 2
    for r in recs:
        assert KEYS <= set(r)
        assert r["spent"] <= r["budget"]
        assert set(r["selected"]) == {"candidate", "checkpoint"}
    ours = [r for r in recs if r["strategy"] == "ours" and r["budget"] == 80_000]
    assert all(len(r["history"]) == 4 for r in ours)  # 80K / 20K iterations
    best = [r for r in recs if r["strategy"] == "best"]
    assert all(r["score"] <= 100.0 + 1e-9 for r in best)


def test_deterministic_and_parallel_equals_serial(banks):
    spec = ReplaySpec(budgets=(40_000,), seeds=(3,), strategies=("oe", "ours"))
    a = replay(banks, spec, workers=1)
    b = replay(banks, spec, workers=2)
    assert a == b


def test_seeds_change_evaluation_draws(banks):
    spec = ReplaySpec(budgets=(80_000,), seeds=(0, 1, 2, 3), strategies=("ours",))
    recs = replay(banks[:1], spec)
    assert len({tuple(h["estimate"] for h in r["history"]) for r in recs}) > 1


def test_bad_inputs(banks, tmp_path):
    with pytest.raises(O2OError, match="unknown strategy"):
        ReplaySpec(budgets=(10,), seeds=(0,), strategies=("nope",))
    with pytest.raises(BudgetError, match="smaller than one iteration"):
        replay(banks, ReplaySpec(budgets=(15_000,), seeds=(0,)))
    with pytest.raises(BankError, match="needs 10 checkpoints, the bank has 9"):
        replay(banks, ReplaySpec(budgets=(90_000,), seeds=(0,)))
    with pytest.raises(BankError):
        replay([str(tmp_path / "missing.json")], ReplaySpec(budgets=(20_000,), seeds=(0,)))


def test_ours_config_travels_to_workers(banks):
    cfg = OursConfig(pseudo_observations=2)
    spec = ReplaySpec(budgets=(80_000,), seeds=(0,), strategies=("ours",), ours=cfg)
    assert replay(banks, spec, workers=2)[0]["history"]


def test_rank_by_another_field(tmp_path):
    from o2o_select.core.bank import load_bank
    from o2o_select.experiments.replay import rank_by

    bank = synth_bank(n_candidates=4, n_checkpoints=5, episodes_per_checkpoint=5)
    for c in bank.candidates:
        c.extra["critic"] = -c.ope  # the critic reverses the OPE ranking
    p = tmp_path / "b.json"
    write_bank(bank, p)
    by_ope = replay([str(p)], ReplaySpec(budgets=(20_000,), seeds=(0,), strategies=("ope",)))
    by_critic = replay(
        [str(p)], ReplaySpec(budgets=(20_000,), seeds=(0,), strategies=("ope",), ope_field="critic")
    )
    top_ope = max(bank.candidates, key=lambda c: c.ope).name
    bottom_ope = min(bank.candidates, key=lambda c: c.ope).name
    assert by_ope[0]["selected"]["candidate"] == top_ope != bottom_ope
    assert by_critic[0]["selected"]["candidate"] == bottom_ope
    assert rank_by(load_bank(p), "ope").candidates[0].ope == bank.candidates[0].ope
    with pytest.raises(BankError, match="field 'fqe'"):
        replay([str(p)], ReplaySpec(budgets=(20_000,), seeds=(0,), ope_field="fqe"))


def test_replay_cached_reuses_only_unchanged_banks(banks, tmp_path, monkeypatch):
    import shutil

    from o2o_select.experiments import replay as rp

    own = [str(tmp_path / Path(b).name) for b in banks]
    for b, o in zip(banks, own, strict=True):
        shutil.copy(b, o)
    cache = tmp_path / "cache.json.gz"
    spec = ReplaySpec(budgets=(40_000,), seeds=(0, 1), strategies=("oe", "ft", "ours"))
    want = [dataclasses.replace(r, history=None) for r in replay_runs(own, spec, workers=1)]
    seen = []
    first = rp.replay_cached([(spec, own)], cache, workers=2, progress=seen.append)
    assert [r.reused for r in first] == [False, False] and sorted(seen) == sorted(own)
    assert [r.path for r in first] == own
    assert [x for r in first for x in r.records] == want
    again = rp.replay_cached([(spec, own)], cache)
    assert [r.reused for r in again] == [True, True]
    assert [x for r in again for x in r.records] == want
    # A changed bank, a changed spec and changed code are replayed, never reused.
    write_bank(synth_bank(dataset="random", n_candidates=6, n_checkpoints=9, seed=7), own[0])
    assert [r.reused for r in rp.replay_cached([(spec, own)], cache)] == [False, True]
    spec2 = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe", "ft", "ours"))
    assert [r.reused for r in rp.replay_cached([(spec2, own)], cache)] == [False, False]
    monkeypatch.setattr(rp, "code_fingerprint", lambda: "other code")
    assert [r.reused for r in rp.replay_cached([(spec2, own)], cache)] == [False, False]
    # An unreadable cache is replayed over, not an error; fresh ignores a good one.
    cache.write_bytes(b"not gzip")
    with pytest.warns(rp.ReplayCacheWarning, match="differs from the recorded"):
        assert [r.reused for r in rp.replay_cached([(spec2, own)], cache)] == [False, False]
    assert [r.reused for r in rp.replay_cached([(spec2, own)], cache, fresh=True)] == [False] * 2


def test_edited_saved_replays_never_reach_a_table(banks, tmp_path):
    """Issue 22.17: an edit to a report's replays.json.gz showed up in the tables unnoticed."""
    import gzip
    import json

    from o2o_select.experiments import replay as rp

    cache = tmp_path / "replays.json.gz"
    spec = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe", "ft"))
    want = [r.records for r in rp.replay_cached([(spec, banks)], cache, workers=1)]
    doc = json.loads(gzip.decompress(cache.read_bytes()))
    for e in doc["banks"].values():
        e["records"][0]["score"] = 12345.0
    cache.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.warns(rp.ReplayCacheWarning, match="replayed again"):
        got = rp.replay_cached([(spec, banks)], cache, workers=1)
    assert [r.reused for r in got] == [False, False] and [r.records for r in got] == want
    (tmp_path / "replays.json.gz.sha256").unlink()
    with pytest.warns(rp.ReplayCacheWarning, match="no recorded sha256"):
        assert not any(r.reused for r in rp.replay_cached([(spec, banks)], cache, workers=1))
    assert all(r.reused for r in rp.replay_cached([(spec, banks)], cache, workers=1))


def test_spec_fingerprint_follows_what_recommended_names(monkeypatch):
    import o2o_select.core.strategies as st
    from o2o_select.experiments import replay as rp

    uses = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe", "recommended"))
    other = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe",))
    before = rp.spec_fingerprint(uses), rp.spec_fingerprint(other), rp.code_fingerprint()
    monkeypatch.setattr(st, "RECOMMENDED", "ft")
    monkeypatch.setattr(st, "RECOMMENDED_CONFIG", None)
    after = rp.spec_fingerprint(uses), rp.spec_fingerprint(other), rp.code_fingerprint()
    assert after[0] != before[0] and after[1:] == before[1:]


def test_code_fingerprint_follows_the_decision_core_but_not_how_files_are_written(
    tmp_path, monkeypatch
):
    import shutil

    import o2o_select
    from o2o_select.experiments import replay as rp

    pkg = tmp_path / "o2o_select"
    shutil.copytree(Path(o2o_select.__file__).parent, pkg)
    monkeypatch.setattr(o2o_select, "__file__", str(pkg / "__init__.py"))
    base = rp.code_fingerprint()
    with open(pkg / "core" / "fsutil.py", "a") as f:
        f.write("# a comment\n")
    assert rp.code_fingerprint() == base
    with open(pkg / "core" / "ledger.py", "a") as f:
        f.write("# a comment\n")
    assert rp.code_fingerprint() != base


def test_replay_cached_interrupted_keeps_what_it_had_not_reached(banks, tmp_path, monkeypatch):
    import gzip
    import json

    from o2o_select.experiments import replay as rp

    cache = tmp_path / "cache.json.gz"
    spec = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe", "ft"))

    def n_saved() -> int:
        return len(json.loads(gzip.decompress(cache.read_bytes()))["banks"])

    rp.replay_cached([(spec, banks)], cache, workers=1)
    assert n_saved() == 2
    monkeypatch.setattr(rp, "code_fingerprint", lambda: "new code")
    real = rp._replay_path

    def dies_on_the_second(path, s):
        if path == banks[1]:
            raise KeyboardInterrupt
        return real(path, s)

    monkeypatch.setattr(rp, "_replay_path", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        rp.replay_cached([(spec, banks)], cache, workers=1)
    assert n_saved() == 3  # the first bank's new replay beside both old ones
    monkeypatch.setattr(rp, "_replay_path", real)
    assert [r.reused for r in rp.replay_cached([(spec, banks)], cache, workers=1)] == [True, False]
    assert n_saved() == 2  # a finished call keeps only its own banks


def test_a_malformed_saved_record_is_replayed_not_trusted(banks, tmp_path):
    """A saved record that does not read as a ReplayRecord (hash recorded anew) is replayed."""
    import gzip
    import json

    from o2o_select.core.fsutil import record_sha256
    from o2o_select.experiments import replay as rp

    cache = tmp_path / "replays.json.gz"
    spec = ReplaySpec(budgets=(40_000,), seeds=(0,), strategies=("oe",))
    want = [r.records for r in rp.replay_cached([(spec, banks[:1])], cache, workers=1)]
    doc = json.loads(gzip.decompress(cache.read_bytes()))
    for e in doc["banks"].values():
        e["records"][0]["seed"] = "zero"
    cache.write_bytes(gzip.compress(json.dumps(doc).encode()))
    record_sha256(cache)  # a consistent file whose record is wrong
    with pytest.warns(rp.ReplayCacheWarning, match="budget and seed must be integers"):
        got = rp.replay_cached([(spec, banks[:1])], cache, workers=1)
    assert [r.reused for r in got] == [False] and [r.records for r in got] == want

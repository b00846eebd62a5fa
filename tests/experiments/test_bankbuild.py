"""``o2o bank build``: a tiny real bank on Pendulum-v1, resume after a kill, bad input."""

from __future__ import annotations

import pytest

pytest.importorskip("d3rlpy")

import gzip
import json
from pathlib import Path
from typing import Any

import o2o_select.cli.bankbuild  # noqa: F401  (registers `bank build` until cli._register does)
from o2o_select.cli import main

J, M, K = 2, 2, 200  # Pendulum-v1 episodes are 200 steps: one training episode per iteration
POOL = [
    {"name": "IQL-a", "algo": "IQL", "hidden_units": [32, 32], "batch_size": 32},
    {"name": "ReBRAC-a", "algo": "ReBRAC", "hidden_units": [32, 32], "batch_size": 32},
]


def _args(tmp: Path, *extra: str) -> list[str]:
    return [
        "bank",
        "build",
        "--env",
        "Pendulum-v1",
        "--dataset",
        "random",
        "--dataset-size",
        "600",
        "-J",
        str(J),
        "-M",
        str(M),
        "-o",
        str(tmp / "bank.json.gz"),
        "--out",
        str(tmp / "run"),
        "--pool",
        str(tmp / "pool.json"),
        "--pretrain-steps",
        "50",
        "--ope-steps",
        "50",
        "--finetune-steps",
        str(K),
        "--workers",
        "1",
        "-q",
        *extra,
    ]


class _Counts:
    """Counts evaluations and fine-tuning iterations; can simulate a kill."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        import o2o_select.rl.evaluate as ev
        from o2o_select.rl.live import LiveArena

        self.evals = 0
        self.finetunes = 0
        self.kill_at: int | None = None
        real_eval, real_ft = ev.evaluate_episodes, LiveArena.perform_finetune

        def evaluate(*a: Any, **kw: Any) -> Any:
            self.evals += 1
            if self.kill_at is not None and self.evals == self.kill_at:
                raise KeyboardInterrupt
            return real_eval(*a, **kw)

        def finetune(arena: Any, i: int) -> None:
            self.finetunes += 1
            real_ft(arena, i)

        monkeypatch.setattr(ev, "evaluate_episodes", evaluate)
        monkeypatch.setattr(LiveArena, "perform_finetune", finetune)

    def reset(self) -> None:
        self.evals = self.finetunes = 0
        self.kill_at = None


def _bank(path: Path) -> dict[str, Any]:
    with gzip.open(path, "rt") as f:
        return json.load(f)  # type: ignore[no-any-return]


@pytest.mark.slow
def test_build_resume_and_complete(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    check_banks,
) -> None:
    (tmp_path / "pool.json").write_text(json.dumps(POOL))
    out, run = tmp_path / "bank.json.gz", tmp_path / "run"
    n = _Counts(monkeypatch)

    # 1. killed while evaluating IQL-a's checkpoint 2 (after its fine-tuning was saved)
    n.kill_at = 3
    assert main(_args(tmp_path)) == 130
    rec = json.loads((run / "bank" / "IQL-a.json").read_text())
    assert len(rec["checkpoints"]) == 2 and (run / "bank" / "ft" / "IQL-a" / "ft_2.json").is_file()
    assert not (run / "bank" / "ReBRAC-a.json").exists() and not out.exists()
    assert n.finetunes == 2
    pretrained = run / "candidates" / "IQL-a" / "pretrained.d3"
    stamps = {
        p: p.stat().st_mtime_ns for p in (pretrained, run / "bank" / "ft" / "IQL-a" / "ft_1.d3")
    }

    # 2. resumed: IQL-a only evaluates ft_2; ReBRAC-a is built from scratch
    n.reset()
    assert main(_args(tmp_path)) == 0
    assert (n.evals, n.finetunes) == (1 + (J + 1), J)
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # nothing redone
    check_banks([out])
    bank = _bank(out)
    assert (bank["env"], bank["dataset"], bank["seed"]) == ("Pendulum-v1", "random", 0)
    assert bank["finetune_steps"] == bank["eval_steps"] == K
    prov = json.loads((run / "offline.json").read_text())
    assert bank["random_value"] == prov["random_value"]  # from the dataset's provenance
    assert bank["behavior_value"] == pytest.approx(prov["behavior_value"])
    assert [c["name"] for c in bank["candidates"]] == ["IQL-a", "ReBRAC-a"]
    for c in bank["candidates"]:
        assert c["ope"] == c["fqe"] and "critic" in c and c["hparams"]["batch_size"] == 32
        assert len(c["checkpoints"]) == J + 1
        assert "train" not in c["checkpoints"][0]
        for p in c["checkpoints"]:
            assert p["lengths"] == [200] * M
        for p in c["checkpoints"][1:]:
            assert p["train"]["lengths"] == [200]  # one exploration episode per iteration
    assert bank["provenance"]["iterations"] == J and "d3rlpy" in bank["provenance"]["versions"]
    # [bank] probe_states (BankConfig's default, as in o2o experiment): 256 of the 600 states
    assert len(bank["probe_states"]) == 256 and len(bank["probe_states"][0]) == 3
    assert all(len(c["probe_actions"]) == 256 for c in bank["candidates"])
    first = out.read_bytes()

    # 3. a record cut short is completed by re-evaluating, reproducibly
    rp = run / "bank" / "ReBRAC-a.json"
    rec = json.loads(rp.read_text())
    rec["checkpoints"] = rec["checkpoints"][:J]
    rp.write_text(json.dumps(rec))
    n.reset()
    assert main(_args(tmp_path)) == 0
    assert (n.evals, n.finetunes) == (1, 0)
    assert out.read_bytes() == first

    # 3b. checkpoints an older version wrote (no recorded sha256) are not loaded: the
    # candidate is rebuilt from its pretrained policy, to the same bank
    ft = run / "bank" / "ft" / "IQL-a"
    for side in ft.glob("ft_*.d3.sha256"):
        side.unlink()
    rp = run / "bank" / "IQL-a.json"
    rec = json.loads(rp.read_text())
    rec["checkpoints"] = rec["checkpoints"][:J]
    rp.write_text(json.dumps(rec))
    n.reset()
    capsys.readouterr()
    assert main(_args(tmp_path)) == 0
    assert (n.evals, n.finetunes) == (J + 1, J)
    err = capsys.readouterr().err
    assert f"IQL-a: {J} fine-tuning checkpoint(s) carry no recorded sha256" in err
    assert out.read_bytes() == first

    # 4. finished: nothing is redone
    n.reset()
    stamps = {p: p.stat().st_mtime_ns for p in (run / "bank").glob("*.json")}
    assert main(_args(tmp_path)) == 0
    assert (n.evals, n.finetunes) == (0, 0)
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert out.read_bytes() == first

    # 5. other settings on the same run folder are refused, naming the record and field
    capsys.readouterr()
    assert main([*_args(tmp_path), "--seed", "0", "-M", "3"]) == 2
    # the last line: run_offline logs its summary even with -q
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: ") and "IQL-a.json" in err and "eval_episodes" in err


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["-J", "0"], "--iterations"),
        (["-M", "0"], "--eval-episodes"),
        (["--finetune-steps", "0"], "--finetune-steps"),
        (["--dataset", "nope.h5"], "nope.h5"),
    ],
)
def test_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], needle: str
) -> None:
    (tmp_path / "pool.json").write_text(json.dumps(POOL))
    assert main([*_args(tmp_path), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and needle in err, err
    assert "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # refused before any work


def test_dataset_name_and_random_value(tmp_path: Path) -> None:
    from o2o_select.experiments.bankbuild import dataset_name, random_policy_value
    from o2o_select.experiments.offline import OfflineConfig

    f = tmp_path / "hopper-mixed.hdf5"
    f.write_bytes(b"")
    assert dataset_name(OfflineConfig("Pendulum-v1", "medium"), {}) == "medium"
    assert dataset_name(OfflineConfig("Pendulum-v1", str(f)), {"kind": "expert"}) == "expert"
    assert dataset_name(OfflineConfig("Pendulum-v1", str(f)), {}) == "hopper-mixed"
    v = random_policy_value("Pendulum-v1", 1, seed=3)
    assert v == random_policy_value("Pendulum-v1", 1, seed=3) and -2000 < v < 0

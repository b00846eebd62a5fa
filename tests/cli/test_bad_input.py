"""Hostile or broken input through the real CLI: a one-line error, never a traceback (issue 8)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from o2o_select.cli import main

SMALL = ["--candidates", "3", "--checkpoints", "6", "--episodes", "2"]


@pytest.fixture
def bank_text(tmp_path: Path) -> str:
    out = tmp_path / "b.json"
    assert main(["bank", "synth", "-o", str(out), *SMALL]) == 0
    return out.read_text()


def _one_line_error(capsys: pytest.CaptureFixture[str], needle: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and "Traceback" not in "\n".join(err), err
    assert needle in err[-1], err
    return err[-1]


def _mutated(bank_text: str, fn) -> str:
    d = json.loads(bank_text)
    fn(d)
    return json.dumps(d)


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda t: "[" * 100_000, "nested too deeply"),
        (
            lambda t: _mutated(
                t, lambda d: d["candidates"][0].__setitem__("ope", 12345.678)
            ).replace("12345.678", "1" + "0" * 400),
            "ope must be a finite number",
        ),
        (
            lambda t: _mutated(
                t, lambda d: d["candidates"][1].__setitem__("name", d["candidates"][0]["name"])
            ),
            "name already used by candidate 0",
        ),
        (
            lambda t: _mutated(t, lambda d: d.__setitem__("finetune_steps", 10**30)),
            "finetune_steps must be a positive",
        ),
        (
            lambda t: _mutated(
                t, lambda d: d["candidates"][0]["checkpoints"][1]["lengths"].__setitem__(0, 10**30)
            ),
            "lengths[0] = 1000000000000000000000000000000 is larger than",
        ),
    ],
)
def test_bad_banks_are_refused_in_one_line(tmp_path, capsys, bank_text, make, needle):
    bad = tmp_path / "bad.json"
    bad.write_text(make(bank_text))
    capsys.readouterr()
    assert main(["bank", "validate", str(bad)]) == 1
    _one_line_error(capsys, needle)
    assert main(["replay", str(bad), "--budget", "20000", "--seeds", "1", "--workers", "1"]) == 2
    _one_line_error(capsys, needle)


def _d4rl(path: Path, n: int = 400, provenance: dict | None = None) -> Path:
    import h5py

    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        f["observations"] = rng.normal(size=(n, 3)).astype(np.float32)
        f["actions"] = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
        f["rewards"] = rng.normal(size=n).astype(np.float32)
        f["terminals"] = np.zeros(n, bool)
        t = np.zeros(n, bool)
        t[199::200] = True
        f["timeouts"] = t
        if provenance is not None:
            f.attrs["o2o_provenance"] = json.dumps(provenance)
    return path


def test_hdf5_declaring_1e11_rows_is_refused_before_reading(tmp_path, capsys):
    import h5py

    p = _d4rl(tmp_path / "huge.hdf5")
    with h5py.File(p, "a") as f:
        del f["observations"]
        f.create_dataset("observations", shape=(10**11, 3), dtype=np.float32, chunks=(1024, 3))
    assert p.stat().st_size < 100_000
    assert main(["dataset", "info", str(p)]) == 2
    _one_line_error(capsys, "more than this machine can load")


def test_provenance_with_a_bad_partial_episodes_is_refused(tmp_path, capsys):
    from o2o_select.rl.datasets import PROVENANCE_ATTR

    p = _d4rl(tmp_path / "prov.hdf5")
    import h5py

    with h5py.File(p, "a") as f:
        f.attrs[PROVENANCE_ATTR] = json.dumps({"partial_episodes": 5})
    assert main(["dataset", "info", str(p)]) == 2
    _one_line_error(capsys, "partial_episodes must be a list of episode indices")


@pytest.mark.parametrize(
    "entry, needle",
    [
        ({"name": "a", "algo": "IQL", "batch_size": -4}, "batch_size"),
        ({"name": "a", "algo": "IQL", "actor_learning_rate": -1}, "actor_learning_rate"),
        ({"name": "a", "algo": "IQL", "gamma": 5}, "gamma"),
        ({"name": "a", "algo": "IQL", "hidden_units": [10**8]}, "hidden_units"),
        # 22.20: networks that could only end in an allocation failure
        ({"name": "a", "algo": "IQL", "hidden_units": [16384] * 64}, "at most 16 hidden layers"),
        ({"name": "a", "algo": "IQL", "hidden_units": [4096] * 3}, "weights between the hidden"),
        (
            {
                "name": "a",
                "algo": "IQL",
                "critic_encoder_factory": {
                    "type": "vector",
                    "params": {"hidden_units": [8192, 8]},
                },
            },
            "at most 4096 units",
        ),
        ({"name": "a\n", "algo": "IQL"}, "candidate name"),
        ({"name": "a", "algo": "IQL", "gamma": 1e400}, "gamma"),
    ],
)
def test_bad_pool_values_are_refused(tmp_path, capsys, entry, needle):
    pool = tmp_path / "pool.json"
    pool.write_text(json.dumps([entry]).replace("Infinity", "1e400"))
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                "--env",
                "Pendulum-v1",
                "--dataset",
                "random",
                "--budget",
                "1000",
                "--pool",
                str(pool),
                "--out",
                str(out),
                "--workers",
                "1",
            ]
        )
        == 2
    )
    _one_line_error(capsys, needle)
    assert not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        [
            "run",
            "--env",
            "Pendulum-v1",
            "--dataset",
            "random",
            "--budget",
            "1000",
            "--workers",
            "0",
        ],
        ["replay", "B", "--budget", "100", "--workers", "0"],
        ["compare", "B", "--budget", "100", "--workers", "0"],
    ],
)
def test_workers_zero_is_refused(tmp_path, capsys, args):
    args = [str(tmp_path / "b.json") if a == "B" else a for a in args]
    (tmp_path / "b.json").write_text("{}")
    assert main(args) == 2
    _one_line_error(capsys, "--workers must be >= 1")


@pytest.fixture
def evil_module(tmp_path, monkeypatch):
    """A module that, if ever imported, leaves a marker file."""
    marker = tmp_path / "imported"
    (tmp_path / "o2o_i8_evil.py").write_text(
        f"open({str(marker)!r}, 'w').close()\nclass Env: pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield marker
    sys.modules.pop("o2o_i8_evil", None)


def test_env_factory_named_by_env_is_imported_and_checked(tmp_path, capsys, evil_module):
    assert (
        main(
            [
                "run",
                "--env",
                "o2o_i8_evil:Env",
                "--dataset",
                "random",
                "--budget",
                "1000",
                "--out",
                str(tmp_path / "r"),
                "--workers",
                "1",
            ]
        )
        == 2
    )
    # Named by --env itself, the factory path is the user's own code: imported, and
    # refused in one line because what it returns is no env; nothing was written.
    _one_line_error(capsys, "returned a Env, not a gymnasium env")
    assert evil_module.exists() and not (tmp_path / "r").exists()


def _fake_run(tmp_path: Path, env: str = "Pendulum-v1") -> Path:
    from o2o_select.experiments.live_run import OnlineConfig, RunConfig
    from o2o_select.experiments.offline import OfflineConfig

    d = tmp_path / "run"
    d.mkdir()
    pool = d / "pool.json"
    pool.write_text(json.dumps([{"name": "iql", "algo": "IQL"}]))
    cfg = RunConfig(
        OfflineConfig(env="Pendulum-v1", dataset="random", pool=str(pool)),
        OnlineConfig(budget=1000, strategies=("ours",)),
    ).to_dict()
    cfg["offline"]["env"] = env
    (d / "config.json").write_text(json.dumps(cfg))
    return d


def test_env_with_a_module_import_in_config_json_is_refused_at_resume(
    tmp_path, capsys, evil_module
):
    d = _fake_run(tmp_path, env="o2o_i8_evil:Env")
    assert main(["run", "--resume", str(d)]) == 2
    _one_line_error(capsys, "is a factory path, which imports and runs that module")
    assert not evil_module.exists()


def test_env_factory_from_a_config_file_needs_env_to_name_it(tmp_path, capsys, evil_module):
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        '[offline]\nenv = "o2o_i8_evil:Env"\ndataset = "random"\n[online]\nbudget = 1000\n'
    )
    args = ["run", "--config", str(cfg), "--out", str(tmp_path / "r"), "--workers", "1"]
    assert main(args) == 2
    _one_line_error(capsys, "give --env o2o_i8_evil:Env to allow it")
    assert not evil_module.exists() and not (tmp_path / "r").exists()


def test_gymnasium_module_import_form_stays_refused(tmp_path, capsys, evil_module):
    d = _fake_run(tmp_path, env="o2o_i8_evil:Env-v0")
    assert main(["run", "--resume", str(d)]) == 2
    _one_line_error(capsys, "neither a plain gymnasium id")
    assert not evil_module.exists()


@pytest.mark.parametrize(
    "opts, needle",
    [
        (["--candidate", "../../../etc", "--strategy", "ours"], "--candidate"),
        (["--candidate", "iql", "--strategy", "../../x"], "--strategy"),
    ],
)
def test_export_validates_candidate_and_strategy(tmp_path, capsys, opts, needle):
    d = _fake_run(tmp_path)
    assert main(["export", str(d), *opts, "--checkpoint", "0", "-o", str(tmp_path / "x.d3")]) == 2
    _one_line_error(capsys, needle)


def test_replay_json_that_cannot_be_written_fails_before_any_work(tmp_path, capsys, bank_text):
    bank = tmp_path / "b.json"
    bank.write_text(bank_text)
    (tmp_path / "file").write_text("")
    capsys.readouterr()
    assert (
        main(
            [
                "replay",
                str(bank),
                "--budget",
                "20000",
                "--seeds",
                "1",
                "--workers",
                "1",
                "--json",
                str(tmp_path / "file" / "sub" / "r.json"),
            ]
        )
        == 2
    )
    cap = capsys.readouterr()
    assert cap.out == "" and "--json" in cap.err.strip().splitlines()[-1]


@pytest.mark.parametrize("seed", ["4294967296", str(2**31), "-1"])
def test_a_seed_outside_its_range_is_refused_naming_the_key_before_a_run_folder(
    tmp_path, capsys, seed
):
    """Issue 22.22: seeds outside [0, 2^32) passed validation, a run folder was made, then an
    error that did not name the key."""
    out = tmp_path / "r"
    args = ["run", "--env", "Pendulum-v1", "--dataset", "random", "--budget", "1000"]
    rc = main([*args, f"--seed={seed}", "--out", str(out)])
    assert rc == 2
    line = _one_line_error(capsys, "seed")
    assert "2^31" in line or "-1" in line, line
    assert not out.exists()
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[offline]\nenv = 'Pendulum-v1'\ndataset = 'random'\nseed = {seed}\n")
    assert main(["config", "show", str(cfg)]) == 2
    _one_line_error(capsys, "seed")
    exp = tmp_path / "e.toml"
    exp.write_text(f'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\nseeds = [{seed}]\n')
    assert main(["experiment", str(exp), "--plan"]) == 2
    _one_line_error(capsys, "[suite] seeds")

"""``o2o dataset make|info`` through the real entry point."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from o2o_select.cli import main

TINY = ["--random-episodes", "1", "--max-episode-steps", "50", "-q"]


def _one_line_error(capsys: pytest.CaptureFixture[str], needle: str) -> None:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and needle in err, err
    assert "\n" not in err and "Traceback" not in err


@pytest.mark.slow
def test_make_and_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pend-random.hdf5"
    rc = main(["dataset", "make", "Pendulum-v1", "random", "-n", "60", "-o", str(out), *TINY])
    assert rc == 0 and out.is_file()
    assert "60 transitions" in capsys.readouterr().out
    with h5py.File(out) as f:
        assert f["observations"].shape == (60, 3)

    assert main(["dataset", "info", str(out), "--json", "--env", "Pendulum-v1"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["format"] == "d4rl" and d["transitions"] == 60 and d["episodes"] == 2
    assert d["partial_episodes"] == 1
    assert d["provenance"]["kind"] == "random" and "random_value" in d["provenance"]
    assert np.isfinite(d["behavior_value"]) and set(d["returns"]) == {"mean", "std", "min", "max"}

    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "behavior value" in text and "transitions        60" in text and "random_value" in text

    # No overwrite without --force; with it, fine.
    assert (
        main(["dataset", "make", "Pendulum-v1", "random", "-n", "60", "-o", str(out), *TINY]) == 2
    )
    _one_line_error(capsys, "file exists")
    rc = main(
        ["dataset", "make", "Pendulum-v1", "random", "-n", "20", "-o", str(out), "--force", *TINY]
    )
    assert rc == 0
    capsys.readouterr()
    assert main(["dataset", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["transitions"] == 20


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["make", "Pendulum-v1", "expertish", "-n", "5", "-o", "{tmp}/x.hdf5"],
            "unknown dataset kind",
        ),
        (["make", "Pendulum-v1", "random,medium", "-n", "5", "-o", "{tmp}/x.hdf5"], "{kind}"),
        (
            ["make", "Pendulum-v1", "random", "-n", "5", "-o", "{tmp}/x.hdf5", "--hidden", "a,b"],
            "--hidden",
        ),
        (["make", "Pendulum-v1", "random", "-n", "5", "-o", "{tmp}/no/x.hdf5"], "does not exist"),
        (
            ["make", "NoSuchEnv-v9", "random", "-n", "5", "-o", "{tmp}/x.hdf5", "-q"],
            "unknown environment",
        ),
        (["info", "{tmp}/missing.hdf5"], "no such dataset file"),
    ],
)
def test_bad_input_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    argv = ["dataset", *(a.replace("{tmp}", str(tmp_path)) for a in args)]
    assert main(argv) == 2
    _one_line_error(capsys, needle)


def test_info_env_mismatch(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "d.hdf5"
    n = 6
    with h5py.File(p, "w") as f:
        f["observations"] = np.zeros((n, 5), np.float32)
        f["actions"] = np.zeros((n, 1), np.float32)
        f["rewards"] = np.ones(n, np.float32)
        f["terminals"] = np.array([0, 0, 1, 0, 0, 1], bool)
        f["timeouts"] = np.zeros(n, bool)
    assert main(["dataset", "info", str(p)]) == 0
    assert "(none)" in capsys.readouterr().out
    assert main(["dataset", "info", str(p), "--env", "Pendulum-v1"]) == 2
    _one_line_error(
        capsys, "observation shape (5,) does not match Pendulum-v1's observation shape (3,)"
    )


def test_random_steps_default_has_one_home() -> None:
    """``--random-steps``' help and the behaviour SAC read the warm-up cap from one constant."""
    from o2o_select.cli.dataset import OPTIONS
    from o2o_select.rl.datasets.config import RANDOM_STEPS_CAP, warmup_steps

    assert f"min({RANDOM_STEPS_CAP}, " in OPTIONS.help("random_steps", "x")
    assert warmup_steps(50_000, None) == 5_000
    assert warmup_steps(10**6, None) == RANDOM_STEPS_CAP
    assert warmup_steps(10**6, 7) == 7

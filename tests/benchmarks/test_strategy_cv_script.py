"""benchmarks/strategy_cv.py refuses what it cannot cross-validate, in one line, up front."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "strategy_cv.py"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          env=env, timeout=300)  # fmt: skip


def test_banks_of_one_env_are_refused_before_any_replay(tmp_path: Path) -> None:
    one_env = sorted((ROOT / "benchmarks" / "suite-v2" / "banks").glob("Hopper*.json.gz"))[:2]
    out = tmp_path / "cv"
    res = _run(*map(str, one_env), "--out", str(out))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "strategy_cv: banks: leave-one-env-out needs banks of at least 2 envs, "
        "got ['HopperBulletEnv-v0']"
    ]
    assert not out.exists()  # nothing replayed, nothing written


def test_an_unreadable_bank_is_one_line(tmp_path: Path) -> None:
    res = _run(str(tmp_path / "missing.json.gz"), "--out", str(tmp_path / "cv"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().startswith(f"strategy_cv: {tmp_path / 'missing.json.gz'}")

"""The runnable examples in examples/ run, and do what they say."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(name: str, folder: Path) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), str(folder)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def _journal(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_own_system_example_selects_within_budget_and_resumes(tmp_path):
    first = _run("own_system.py", tmp_path)
    assert "spent 12000 of 12000 transitions" in first
    events = _journal(tmp_path / "selection.jsonl")
    charges = [e for e in events if e["event"] == "charge"]
    assert sum(e["steps"] for e in charges) == 12000
    assert {e["kind"] for e in charges} == {"finetune", "evaluate"}
    # Run again on the same folder: the storage answers every step, nothing more is asked.
    assert _run("own_system.py", tmp_path).splitlines()[-1] == first.splitlines()[-1]
    assert _journal(tmp_path / "selection.jsonl") == events


@pytest.mark.slow
def test_d3rlpy_custom_env_example_fine_tunes_on_the_env_object(tmp_path):
    pytest.importorskip("d3rlpy")
    out = _run("d3rlpy_custom_env.py", tmp_path)
    assert "spent 1200 of 1200 transitions" in out.splitlines()[-1]
    events = _journal(tmp_path / "selection.jsonl")
    finetunes = [e for e in events if e["event"] == "charge" and e["kind"] == "finetune"]
    assert finetunes, "the recommended strategy fine-tunes the best-looking candidate"
    for e in finetunes:  # every paid iteration left its checkpoint, made with fit_online
        rec = tmp_path / "candidates" / e["candidate"] / f"ft_{e['checkpoint']}.json"
        assert json.loads(rec.read_text())["env_steps"] == 100

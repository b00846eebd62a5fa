"""benchmarks/profile_sweep.py runs on tiny settings and writes a complete, consistent profile."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "profile_sweep.py"
TINY = ["--iterations", "1", "--finetune-steps", "20", "--eval-episodes", "1",
        "--max-episode-steps", "20", "--repeats", "1"]  # fmt: skip


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          env=env, timeout=600)  # fmt: skip


def _module():
    spec = importlib.util.spec_from_file_location("profile_sweep", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("profile_sweep", mod)  # dataclasses look their module up
    spec.loader.exec_module(sys.modules["profile_sweep"])
    return sys.modules["profile_sweep"]


def test_stage_clock_counts_a_nested_call_once():
    clock = _module().StageClock()
    with clock.timing("checkpoint"):
        with clock.timing("setup"):  # inside checkpoint: its time is checkpoint's
            time.sleep(0.01)
    assert clock.calls["checkpoint"] == 1 and clock.calls["setup"] == 0
    assert clock.seconds["checkpoint"] >= 0.01 and clock.seconds["setup"] == 0.0


def test_tiny_profile_writes_every_stage_and_vector_eval_agrees(tmp_path):
    pytest.importorskip("d3rlpy")
    pytest.importorskip("pybullet_envs_gymnasium")
    out = tmp_path / "prof"
    r = _run(*TINY, "--vector-eval", "--vector-episodes", "3", "--no-ray", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "[profile] repeat 1/1 ours: total" in r.stderr
    doc = json.loads((out / "profile.json").read_text())
    assert set(doc) >= {"format", "command", "machine", "settings", "pairs", "stages",
                        "vector_eval"}  # fmt: skip
    assert doc["machine"]["cpu_count"] == os.cpu_count() and doc["machine"]["torch_threads"] == 1
    assert doc["settings"]["finetune_steps"] == 20 and doc["settings"]["max_episode_steps"] == 20
    stages = ["setup", "finetune", "evaluate", "checkpoint", "other", "total"]
    assert list(doc["stages"]) == stages
    (pair,) = doc["pairs"]
    for who in ("ours", "plain"):
        assert all(pair[who]["seconds"][s] > 0 for s in stages), (who, pair[who]["seconds"])
    for row in doc["stages"].values():
        assert all(row[k]["min"] > 0 for k in ("ours_s", "plain_s", "ratio"))
    # the two did the same work: same evaluation returns at checkpoints 0 and 1
    assert pair["plain_matches_ours"] and len(pair["ours"]["returns"]) == 2
    # ours wrote its checkpoints through the timed functions: .d3, buffer, sha256, JSONs
    assert pair["ours"]["calls"]["finetune"] == 1 and pair["ours"]["calls"]["checkpoint"] >= 4
    vec = doc["vector_eval"]
    assert vec["episodes"] == 3 and len(vec["returns"]["sequential"]) == 3
    # A batched forward pass rounds differently from a one-row pass (float32 last digits), so
    # the returns agree closely, not bit for bit; the report says which.
    seq = vec["returns"]["sequential"]
    for how in ("vector", "batched"):
        assert vec["returns"][how] == pytest.approx(seq, rel=1e-4, abs=1e-4)
        assert vec["returns_equal"][how] == (vec["max_abs_diff"][how] == 0.0)
    assert 0.0 <= vec["batched_action_max_abs_diff"] < 1e-4
    assert all(vec["seconds"][k]["min"] > 0 for k in ("sequential", "vector", "batched"))
    md = (out / "profile.md").read_text()
    assert doc["command"] in md and "quiet" in md and "| finetune |" in md
    assert doc["command"].startswith("OMP_NUM_THREADS=1 python benchmarks/profile_sweep.py")
    assert not (out / "work").exists()  # run folders are removed unless --keep-work


def test_unknown_candidate_is_refused_in_one_line(tmp_path):
    pytest.importorskip("d3rlpy")
    r = _run("--candidate", "NoSuch-bs1", "--out", str(tmp_path))
    assert r.returncode == 2
    assert "error: --candidate: 'NoSuch-bs1' is not in" in r.stderr
    assert not (tmp_path / "profile.json").exists()


@pytest.mark.slow
def test_ray_overhead_and_cprofile_are_written(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("pybullet_envs_gymnasium")
    r = _run(*TINY, "--ray-tasks", "4", "--cprofile", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    ray = json.loads((tmp_path / "profile.json").read_text())["ray"]
    assert ray["tasks"] == 4 and ray["workers"] == 2
    assert all(ray[k] > 0 for k in ("in_process_s", "ray_cold_s", "ray_warm_s"))
    assert "Ray: `map_tasks` of 4 trivial tasks" in (tmp_path / "profile.md").read_text()
    assert "build_candidate" in (tmp_path / "ours-cprofile.txt").read_text()

"""benchmarks/calibrate_costs.py recovers known per-step costs from a run folder's sweep tasks."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "calibrate_costs.py"


def _module():
    spec = importlib.util.spec_from_file_location("calibrate_costs", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _task(records: Path, name: str, algo: str, cpu_s: float, grad: int, lengths: list[int]):
    rec = {
        "settings": {"spec": {"name": name, "algo": algo}},
        "checkpoints": [{"lengths": lengths}],
    }
    (records / f"{name}.json").write_text(json.dumps(rec))
    info = {"info": {"cpu_s": cpu_s, "grad_steps": grad, "wall_s": cpu_s}}
    (records / f".{name}.done.json").write_text(json.dumps(info))


def _run_folder(tmp_path: Path) -> Path:
    # cpu = a[algo] * grad + 0.001 * eval steps, with a = 0.01 (IQL) and 0.02 (CalQL)
    records = tmp_path / "run" / "banks" / "Env-random-s0-abc" / "records"
    records.mkdir(parents=True)
    cost = {"IQL": 0.01, "CalQL": 0.02}
    for k, (algo, grad, lengths) in enumerate(
        [("IQL", 1000, [100, 50]), ("IQL", 2000, [300]), ("IQL", 500, [10, 10, 980]),
         ("CalQL", 1000, [200]), ("CalQL", 3000, [40, 60]), ("CalQL", 800, [500, 500])]
    ):  # fmt: skip
        cpu = cost[algo] * grad + 0.001 * sum(lengths)
        _task(records, f"{algo}-c{k}", algo, cpu, grad, lengths)
    return tmp_path / "run"


def test_fit_recovers_the_per_step_costs(tmp_path):
    mod = _module()
    tasks = mod.sweep_tasks(_run_folder(tmp_path))
    assert sorted(t[0] for t in tasks) == ["CalQL"] * 3 + ["IQL"] * 3
    assert ("IQL", pytest.approx(10.0 + 0.15), 1000, 150) in tasks  # 0.01 * 1000 + 0.001 * 150
    per_algo, per_eval, sd = mod.fit(tasks)
    assert per_algo == {"CalQL": pytest.approx(0.02), "IQL": pytest.approx(0.01)}
    assert per_eval == pytest.approx(0.001)
    assert sd == pytest.approx(0.0, abs=1e-9)


def test_main_writes_the_table_and_refuses_too_few_tasks(tmp_path, capsys):
    mod = _module()
    run = _run_folder(tmp_path)
    assert mod.main([str(run), "--out", str(tmp_path / "c.md")]) == 2  # 6 tasks < 8
    assert "need 8 or more" in capsys.readouterr().err
    records = run / "banks" / "Env-random-s0-abc" / "records"
    _task(records, "IQL-c6", "IQL", 0.01 * 700 + 0.001 * 70, 700, [70])
    _task(records, "CalQL-c7", "CalQL", 0.02 * 900 + 0.001 * 90, 900, [90])
    assert mod.main([str(run), "--out", str(tmp_path / "c.md")]) == 0
    text = (tmp_path / "c.md").read_text()
    assert "| `fit_online` IQL | 4 | 10.00 |" in text
    assert "| `fit_online` CalQL | 4 | 20.00 |" in text
    assert "| greedy evaluation | 8 | 1.000 |" in text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__]))

"""Select a policy on your own system: a selection driven by hand, ask / tell.

The "system" is a separate process (here a stub that simulates three candidate
policies; in practice a robot, a simulator or a service) that answers two
requests over its stdin/stdout, one JSON line each:

    {"op": "finetune", "name": ..., "checkpoint": j, "steps": n}  -> {"train_returns": [...]}
    {"op": "evaluate", "name": ..., "checkpoint": j, "steps": n}  -> {"returns": [...]}

o2o-select never touches it: it asks what to do next (the budget is charged at
ask), the caller does it, and tells the result.  Run: python examples/own_system.py [DIR]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import o2o_select

EPISODE = 200  # the stub's episode length (transitions)


def serve() -> None:
    """The stub system: candidate i at checkpoint j is worth base + gain * j, noisily."""
    curves = {"cql": (40.0, 1.0), "iql": (35.0, 4.0), "bc": (30.0, -1.0)}
    rng = np.random.default_rng(0)
    for line in sys.stdin:
        req = json.loads(line)
        base, gain = curves[req["name"]]
        value = base + gain * req["checkpoint"]
        n = max(1, req["steps"] // EPISODE)
        returns = (value + rng.normal(0.0, 2.0, n)).tolist()
        key = "train_returns" if req["op"] == "finetune" else "returns"
        print(json.dumps({key: returns}), flush=True)


def main(folder: Path) -> o2o_select.SelectionResult:
    system = subprocess.Popen(
        [sys.executable, __file__, "--serve"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )

    def ask_system(action: o2o_select.FineTuneAction | o2o_select.EvaluateAction) -> dict:
        req = {
            "op": action.kind,
            "name": action.name,
            "checkpoint": action.checkpoint,
            "steps": action.steps,
        }
        system.stdin.write(json.dumps(req) + "\n")
        system.stdin.flush()
        return json.loads(system.stdout.readline())

    # OPE scores from your offline stage (any scores whose order ranks the candidates).
    sel = o2o_select.create_selection(
        {"cql": 41.0, "iql": 38.5, "bc": 30.2},
        behavior_value=30.0,
        budget=12_000,
        finetune_steps=1_000,
        eval_steps=1_000,
        strategy="ours",
        storage=folder / "selection.jsonl",  # run again with the same folder: it resumes
        seed=0,
    )
    while not isinstance(action := sel.ask(), o2o_select.Done):
        answer = ask_system(action)
        if action.kind == "finetune":
            sel.tell(action, o2o_select.FineTuneResult(action.steps, answer["train_returns"]))
        else:
            sel.tell(action, o2o_select.EvaluateResult(action.steps, answer["returns"]))
    system.stdin.close()
    system.wait()
    res = sel.result()
    print(
        f"selected {res.name} checkpoint {res.checkpoint} (estimate {res.estimate:.1f}); "
        f"spent {res.spent} of {res.budget} transitions in {len(res.history)} steps"
    )
    return res


if __name__ == "__main__":
    if sys.argv[1:] == ["--serve"]:
        serve()
    else:
        main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()))

"""An append-only event journal that makes a strategy run resumable.

Every accepted ledger charge and every completed action is appended (one JSON
line, flushed and fsync'ed) *as it happens*.  Resuming re-drives the same
deterministic strategy from the start: actions whose outcome is in the
journal are answered from it -- no work, no charge -- and the ledger starts
with everything the journal says was charged.  A charge whose action never
completed (the process was killed mid-iteration) stays spent: those
transitions happened.  The action is then run again and charged again, and
the ledger still refuses anything past the limit.

Why our own: no well-kept library journals an ask/tell optimiser; optuna's
RDB storage and Ray Tune's experiment checkpoints store trials, not a
budget-charged event stream.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from o2o_select.core.arena import Evaluation
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text
from o2o_select.core.ledger import Charge
from o2o_select.core.strategies.base import Action, FineTune, FineTuned, Outcome


def action_to_dict(a: Action) -> dict[str, Any]:
    if isinstance(a, FineTune):
        return {"type": "finetune", "candidate": a.candidate}
    return {"type": "evaluate", "candidate": a.candidate, "steps": a.steps}


def outcome_to_dict(o: Outcome) -> dict[str, Any]:
    if isinstance(o, FineTuned):
        return {"type": "finetuned", "candidate": o.candidate, "checkpoint": o.checkpoint,
                "train_returns": list(o.train_returns)}
    return {"type": "evaluation", "candidate": o.candidate, "checkpoint": o.checkpoint,
            "estimate": o.estimate, "n_episodes": o.n_episodes, "steps": o.steps, "sd": o.sd}


def outcome_from_dict(d: dict[str, Any]) -> Outcome:
    if d["type"] == "finetuned":
        return FineTuned(int(d["candidate"]), int(d["checkpoint"]),
                         tuple(float(x) for x in d.get("train_returns", ())))
    sd = d.get("sd")
    return Evaluation(int(d["candidate"]), int(d["checkpoint"]), float(d["estimate"]),
                      int(d["n_episodes"]), int(d["steps"]), None if sd is None else float(sd))


class Journal:
    """The event log of one strategy run (``journal.jsonl`` in a run folder)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.charges: list[dict[str, Any]] = []
        self.outcomes: list[dict[str, Any]] = []
        if self.path.exists():
            self._load()
        self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - lives with the object

    def _load(self) -> None:
        lines = self.path.read_text(encoding="utf-8").splitlines()
        for n, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                e = json.loads(line)
            except ValueError:
                if n == len(lines) - 1:
                    break  # torn last line of a killed writer: the event never happened
                raise O2OError(f"{self.path}: line {n + 1} is not valid JSON") from None
            if e.get("event") == "charge":
                self.charges.append(e)
            elif e.get("event") == "outcome":
                self.outcomes.append(e)
            else:
                raise O2OError(f"{self.path}: line {n + 1} has unknown event {e.get('event')!r}")
        # Re-write without a torn tail so appends start on a fresh line.
        atomic_write_text(self.path, "".join(
            json.dumps(e) + "\n" for e in sorted(self.charges + self.outcomes, key=lambda e: int(e["n"]))))

    def spent_before(self, seq: int) -> int:
        """Transitions charged before step ``seq``'s (successful) action was asked.

        Includes charges of attempts that never completed: the strategy saw
        them as spent when it asked.
        """
        n_out = int(self.outcomes[seq]["n"])
        own = max(int(c["n"]) for c in self.charges if int(c["n"]) < n_out)
        return sum(int(c["steps"]) for c in self.charges if int(c["n"]) < own)

    def spent_through(self, seq: int) -> int:
        """Transitions charged up to and including step ``seq``'s action."""
        n_out = int(self.outcomes[seq]["n"])
        return sum(int(c["steps"]) for c in self.charges if int(c["n"]) < n_out)

    @property
    def spent(self) -> int:
        """Transitions charged so far (completed or not)."""
        return sum(int(c["steps"]) for c in self.charges)

    def _write(self, e: dict[str, Any]) -> None:
        e["n"] = len(self.charges) + len(self.outcomes)
        self._fh.write(json.dumps(e) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def record_charge(self, c: Charge) -> None:
        e = {"event": "charge", "kind": c.kind, "steps": c.steps,
             "candidate": c.candidate, "checkpoint": c.checkpoint}
        self._write(e)
        self.charges.append(e)

    def record_outcome(self, seq: int, action: Action, outcome: Outcome) -> None:
        e = {"event": "outcome", "seq": seq, "action": action_to_dict(action),
             "outcome": outcome_to_dict(outcome)}
        self._write(e)
        self.outcomes.append(e)

    def recorded(self, seq: int, action: Action) -> Outcome | None:
        """The recorded outcome of step ``seq`` if it completed; checks the action matches."""
        if seq >= len(self.outcomes):
            return None
        e = self.outcomes[seq]
        if e["seq"] != seq or e["action"] != action_to_dict(action):
            raise O2OError(
                f"{self.path}: resume diverged at step {seq}: the journal has "
                f"{e['action']} but the strategy now asks {action_to_dict(action)}; "
                "was the configuration changed?"
            )
        return outcome_from_dict(e["outcome"])

    def close(self) -> None:
        self._fh.close()

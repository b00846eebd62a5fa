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

import hashlib
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from o2o_select.core.arena import Evaluation
from o2o_select.core.checks import is_int
from o2o_select.core.errors import O2OError
from o2o_select.core.fsutil import atomic_write_text, check_regular_file
from o2o_select.core.jsonutil import refuse_constant as _refuse_constant
from o2o_select.core.ledger import CHARGE_KINDS, Charge
from o2o_select.core.strategies.base import Action, FineTune, FineTuned, Outcome


def action_to_dict(a: Action) -> dict[str, Any]:
    """The JSON form of a strategy action (``finetune`` or ``evaluate``) in a journal."""
    if isinstance(a, FineTune):
        return {"type": "finetune", "candidate": a.candidate}
    return {"type": "evaluate", "candidate": a.candidate, "steps": a.steps}


def outcome_to_dict(o: Outcome) -> dict[str, Any]:
    """The JSON form of an outcome (``finetuned`` or ``evaluation``).

    :func:`outcome_from_dict` inverts it.
    """
    if isinstance(o, FineTuned):
        return {
            "type": "finetuned",
            "candidate": o.candidate,
            "checkpoint": o.checkpoint,
            "train_returns": list(o.train_returns),
        }
    return {
        "type": "evaluation",
        "candidate": o.candidate,
        "checkpoint": o.checkpoint,
        "estimate": o.estimate,
        "n_episodes": o.n_episodes,
        "steps": o.steps,
        "sd": o.sd,
    }


def outcome_from_dict(d: dict[str, Any]) -> Outcome:
    """The outcome of a journal entry written by :func:`outcome_to_dict`."""
    if d["type"] == "finetuned":
        return FineTuned(
            int(d["candidate"]),
            int(d["checkpoint"]),
            tuple(float(x) for x in d.get("train_returns", ())),
        )
    sd = d.get("sd")
    return Evaluation(
        int(d["candidate"]),
        int(d["checkpoint"]),
        float(d["estimate"]),
        int(d["n_episodes"]),
        int(d["steps"]),
        None if sd is None else float(sd),
    )


#: Version 2 chains the lines (each carries ``chain``, a sha256 over the line
#: before it); version 1 journals (unchained) are refused, see :class:`Journal`.
JOURNAL_FORMAT = "o2o-journal/2"
#: The key of each line's chain hash.
CHAIN_KEY = "chain"


def chain_hash(prev: str, event: dict[str, Any]) -> str:
    """The chain hash of ``event`` after a line whose hash is ``prev`` (``""`` for line 1).

    ``sha256(prev + "\\n" + canonical JSON of event without its own hash)``, as an
    append-only log chains its records: editing, inserting, removing or reordering
    any line changes every hash from there on.
    """
    body = {k: v for k, v in event.items() if k != CHAIN_KEY}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(f"{prev}\n{text}".encode()).hexdigest()


class Journal:
    """The event log of one strategy run (``journal.jsonl`` in a run folder).

    Every line carries a chain hash (:func:`chain_hash`) over itself and the
    line before it, so an edited line is refused, not silently believed.
    Charges are also checked against the nominal cost of the action they paid
    for (``finetune_steps`` per iteration; an evaluation's charge equals the
    transitions its outcome records), so even a re-hashed journal cannot
    under-report what a completed action spent.

    Parameters
    ----------
    path
        The journal file; read and checked if it exists, created otherwise.
    header
        What the run is (e.g. ``{"budget": N, "config_sha256": ..., "pool_sha256": ...}``).
        Written as the first line of a new journal; an existing journal must
        carry an equal header, or it is refused (:class:`O2OError`, one line
        naming the first field that differs).  ``None``: no header is written
        or checked (a journal used outside a run folder).
    n_candidates
        When given, every candidate index in the journal must be below it.
    names
        When given, the candidates' names (index order): every charge must
        name one, and the charge an outcome completes must name its candidate.
    finetune_steps, eval_steps
        When given, the nominal costs: every fine-tuning charge must be
        ``finetune_steps``; an evaluation of the default length must be
        charged ``eval_steps``.

    Raises
    ------
    O2OError
        On a malformed line (not an object, unknown event, a charge that is
        not a positive number of transitions of a known kind, an outcome that
        does not parse, events out of order), a line whose chain hash does not
        match, a journal of an older format, a charge that differs from the
        nominal cost of its action, on a header mismatch, and when the charges
        add up to more than the header's budget.
    """

    def __init__(
        self,
        path: str | Path,
        header: dict[str, Any] | None = None,
        n_candidates: int | None = None,
        *,
        names: Sequence[str] | None = None,
        finetune_steps: int | None = None,
        eval_steps: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.header = (
            None if header is None else {"event": "header", "format": JOURNAL_FORMAT, **header}
        )
        self.n_candidates = n_candidates if names is None else len(names)
        self.names = None if names is None else list(names)
        self.finetune_steps = finetune_steps
        self.eval_steps = eval_steps
        self.charges: list[dict[str, Any]] = []
        self.outcomes: list[dict[str, Any]] = []
        self._chain = ""
        self._line_of: dict[int, int] = {}  # event number -> line index in the file
        if self.path.exists():
            self._load()
        elif self.header is not None:
            self.header[CHAIN_KEY] = chain_hash("", self.header)
            self._chain = self.header[CHAIN_KEY]
            atomic_write_text(self.path, json.dumps(self.header) + "\n")
        self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - lives with the object

    def _bad(self, n: int, why: str) -> O2OError:
        return O2OError(f"{self.path}: line {n + 1} {why}; the journal is damaged or was edited")

    def _check_candidate(self, n: int, v: Any) -> None:
        if not is_int(v, 0) or (self.n_candidates is not None and v >= self.n_candidates):
            raise self._bad(n, f"names candidate {v!r}, not one of the run's")

    def _load(self) -> None:
        check_regular_file(self.path, "journal")
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise O2OError(f"{self.path}: unreadable journal ({err})") from None
        found_header: dict[str, Any] | None = None
        kept: list[str] = []
        for n, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                e = json.loads(line, parse_constant=_refuse_constant)
            except RecursionError:
                raise self._bad(n, "is nested too deeply") from None
            except ValueError:
                if n == len(lines) - 1:
                    break  # torn last line of a killed writer: the event never happened
                raise O2OError(f"{self.path}: line {n + 1} is not valid JSON") from None
            if not isinstance(e, dict):
                raise self._bad(n, "is not a JSON object")
            kind = e.get("event")
            if kind == "header" and e.get("format") != JOURNAL_FORMAT:
                raise O2OError(
                    f"{self.path}: a journal of format {e.get('format')!r}, not "
                    f"{JOURNAL_FORMAT!r} (an older o2o-select's, whose lines are not "
                    "chained, so edits cannot be detected); start the run again in a new folder"
                )
            if e.get(CHAIN_KEY) != chain_hash(self._chain, e):
                raise self._bad(
                    n,
                    "does not match the chain hash of the lines before it"
                    if CHAIN_KEY in e
                    else "has no chain hash (an older o2o-select's journal?)",
                )
            self._chain = e[CHAIN_KEY]
            kept.append(line)
            if kind == "header":
                if found_header is not None or self.charges or self.outcomes:
                    raise self._bad(n, "is a second header or a header after events")
                found_header = e
                continue
            if e.get("n") != len(self.charges) + len(self.outcomes) or not is_int(e.get("n"), 0):
                raise self._bad(
                    n,
                    f"has event number {e.get('n')!r}, expected "
                    f"{len(self.charges) + len(self.outcomes)}",
                )
            self._line_of[int(e["n"])] = n
            if kind == "charge":
                self._check_charge(n, e)
                self.charges.append(e)
            elif kind == "outcome":
                self._check_outcome(n, e)
                self._check_paid(n, e)
                self.outcomes.append(e)
            else:
                raise O2OError(f"{self.path}: line {n + 1} has unknown event {kind!r}")
        if self.header is not None:
            self._check_header(found_header)
            budget = self.header.get("budget")
            if isinstance(budget, int) and self.spent > budget:
                raise O2OError(
                    f"{self.path}: charges add up to {self.spent} transitions, more than "
                    f"the budget {budget}; the journal is damaged or was edited"
                )
        self.header = found_header if found_header is not None else self.header
        # Re-write without a torn tail so appends start on a fresh line (the kept
        # lines verbatim: their chain hashes stay valid).
        atomic_write_text(self.path, "".join(line + "\n" for line in kept))

    def _check_header(self, found: dict[str, Any] | None) -> None:
        expected = self.header or {}
        if found is None:
            if self.charges or self.outcomes:
                raise O2OError(
                    f"{self.path}: the journal has no header line (made by an older "
                    "o2o-select, or edited); cannot check it belongs to this run"
                )
            return
        for k in sorted((set(expected) | set(found)) - {CHAIN_KEY}):
            if found.get(k) != expected.get(k):
                raise O2OError(
                    f"{self.path}: the journal was written for {k} = {found.get(k)!r}, "
                    f"but the run folder now has {expected.get(k)!r}; "
                    "config.json or the pool was edited since"
                )

    def _check_charge(self, n: int, e: dict[str, Any]) -> None:
        if e.get("kind") not in CHARGE_KINDS:
            raise self._bad(n, f"charges unknown kind {e.get('kind')!r}")
        if not is_int(e.get("steps"), 1):
            raise self._bad(n, f"charges {e.get('steps')!r} transitions, not a positive integer")
        if not isinstance(e.get("candidate"), str) or not is_int(e.get("checkpoint"), 0):
            raise self._bad(n, "is a charge without a candidate name and checkpoint")
        if self.names is not None and e["candidate"] not in self.names:
            raise self._bad(n, f"charges candidate {e['candidate']!r}, not one of the run's")
        if e["kind"] == "finetune" and self.finetune_steps not in (None, e["steps"]):
            raise self._bad(
                n,
                f"charges {e['steps']} transitions for a fine-tuning iteration, which costs "
                f"{self.finetune_steps}",
            )
        budget = (self.header or {}).get("budget")
        if is_int(budget, 0) and e["steps"] > budget:
            raise self._bad(n, f"charges {e['steps']} transitions, more than the budget {budget}")

    def _nominal(self, action: dict[str, Any]) -> int | None:
        """What the action costs, where the journal knows the nominal costs."""
        if action["type"] == "finetune":
            return self.finetune_steps
        steps = action.get("steps")
        return self.eval_steps if steps is None else int(steps)

    def _check_paid(self, n: int, e: dict[str, Any]) -> None:
        """The charge just before an outcome is the one its action paid: same work, same cost."""
        own = self.charges[-1] if self.charges else None
        if own is None or int(own["n"]) != int(e["n"]) - 1:
            raise self._bad(n, "is an outcome that no charge paid for")
        a, o = e["action"], e["outcome"]
        kind = "finetune" if a["type"] == "finetune" else "evaluate"
        cost = self._nominal(a)
        if own["kind"] != kind or int(own["checkpoint"]) != int(o["checkpoint"]):
            raise self._bad(n, f"completes a {own['kind']} charge of another action")
        if self.names is not None and own["candidate"] != self.names[a["candidate"]]:
            raise self._bad(n, f"completes a charge for {own['candidate']!r}, not its candidate")
        if (cost is not None and own["steps"] != cost) or (
            kind == "evaluate" and own["steps"] != o.get("steps")
        ):
            raise self._bad(
                self._line_of[int(own["n"])],
                f"charges {own['steps']} transitions for an action that costs "
                f"{cost if cost is not None else o.get('steps')}",
            )

    def _check_outcome(self, n: int, e: dict[str, Any]) -> None:
        if e.get("seq") != len(self.outcomes):
            raise self._bad(n, f"is outcome {e.get('seq')!r}, expected {len(self.outcomes)}")
        a, o = e.get("action"), e.get("outcome")
        if not isinstance(a, dict) or a.get("type") not in ("finetune", "evaluate"):
            raise self._bad(n, "has no valid action")
        self._check_candidate(n, a.get("candidate"))
        if a["type"] == "evaluate" and not (a.get("steps") is None or is_int(a.get("steps"), 1)):
            raise self._bad(n, f"evaluates {a.get('steps')!r} transitions")
        if (
            not isinstance(o, dict)
            or o.get("type") != {"finetune": "finetuned", "evaluate": "evaluation"}[a["type"]]
        ):
            raise self._bad(n, "has an outcome that does not match its action")
        try:
            parsed = outcome_from_dict(o)
        except (KeyError, TypeError, ValueError, OverflowError):
            raise self._bad(n, "has an outcome that does not parse") from None
        if parsed.candidate != a["candidate"] or parsed.checkpoint < 0:
            raise self._bad(n, "has an outcome for another candidate")
        if isinstance(parsed, Evaluation) and (
            not math.isfinite(parsed.estimate) or parsed.steps < 1 or parsed.n_episodes < 0
        ):
            raise self._bad(n, "has an evaluation with a non-finite estimate or no transitions")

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
        e[CHAIN_KEY] = self._chain = chain_hash(self._chain, e)
        self._fh.write(json.dumps(e, allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def record_charge(self, c: Charge) -> None:
        """Append a ledger charge to the journal (written and fsynced before it counts)."""
        e = {
            "event": "charge",
            "kind": c.kind,
            "steps": c.steps,
            "candidate": c.candidate,
            "checkpoint": c.checkpoint,
        }
        self._write(e)
        self.charges.append(e)

    def record_outcome(self, seq: int, action: Action, outcome: Outcome) -> None:
        """Append the outcome of step ``seq`` and its action.

        The line is written and fsynced before the step counts.
        """
        e = {
            "event": "outcome",
            "seq": seq,
            "action": action_to_dict(action),
            "outcome": outcome_to_dict(outcome),
        }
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
        """Close the journal file."""
        self._fh.close()

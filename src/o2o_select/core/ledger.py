"""The budget ledger: every online transition is charged to one hard limit."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from o2o_select.core.checks import check_positive_int
from o2o_select.core.errors import BudgetError, BudgetExceededError

#: The kinds of online work a ledger knows.  Costs are explicit per kind.
CHARGE_KINDS = ("finetune", "evaluate")


@dataclass(frozen=True)
class Charge:
    """One charge: ``steps`` online transitions spent on ``kind`` work."""

    kind: str
    steps: int
    candidate: str | None = None
    checkpoint: int | None = None
    spent_after: int = 0


@dataclass
class BudgetLedger:
    """A hard limit on online transitions.

    A charge that would exceed :attr:`limit` is refused with
    :class:`BudgetExceededError` *before* anything runs: callers charge first,
    then act.  ``spent`` may start non-zero when a run resumes.
    """

    limit: int
    spent: int = 0
    charges: list[Charge] = field(default_factory=list)
    #: Called after every accepted charge (e.g. a resume journal).
    listeners: list[Callable[[Charge], None]] = field(
        default_factory=list, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if isinstance(self.limit, bool) or not isinstance(self.limit, int) or self.limit < 0:
            raise BudgetError(f"budget must be a non-negative integer, got {self.limit!r}")
        if self.spent < 0 or self.spent > self.limit:
            raise BudgetError(f"ledger spent {self.spent} is outside [0, {self.limit}]")

    @property
    def remaining(self) -> int:
        """Transitions still available."""
        return self.limit - self.spent

    def can_afford(self, steps: int) -> bool:
        """Whether a charge of ``steps`` transitions would be accepted."""
        return 0 <= steps <= self.remaining

    def charge(
        self,
        kind: str,
        steps: int,
        candidate: str | None = None,
        checkpoint: int | None = None,
    ) -> Charge:
        """Charge ``steps`` transitions, or refuse before anything is spent.

        Raises
        ------
        BudgetExceededError
            If ``steps`` exceeds :attr:`remaining`.
        BudgetError
            If ``kind`` is unknown or ``steps`` is not a positive integer.
        """
        if kind not in CHARGE_KINDS:
            raise BudgetError(f"unknown charge kind {kind!r}; expected one of {CHARGE_KINDS}")
        check_positive_int(steps, f"a {kind} charge", error=BudgetError)
        if steps > self.remaining:
            raise BudgetExceededError(
                f"{kind} of {steps} transitions refused: only {self.remaining} of {self.limit} left"
            )
        self.spent += steps
        c = Charge(kind, steps, candidate, checkpoint, self.spent)
        self.charges.append(c)
        for listener in self.listeners:
            listener(c)
        return c

    def restore(self, spent: int) -> None:
        """Start from ``spent`` transitions already charged (a resumed run)."""
        if spent < 0 or spent > self.limit:
            raise BudgetError(
                f"cannot resume: {spent} transitions were already spent, the budget is {self.limit}"
            )
        self.spent = spent

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (limit, spent and every charge)."""
        return {
            "limit": self.limit,
            "spent": self.spent,
            "charges": [asdict(c) for c in self.charges],
        }

"""Progress of long loops: a tqdm bar on a terminal, periodic status lines elsewhere."""

from __future__ import annotations

import sys
import time
from typing import Any

from o2o_select.logging import get_logger

#: Status lines: INFO records of this module's logger (o2o_select.logging).
_log = get_logger(__name__).info


class StatusLine:
    """Periodic one-line progress (the ``o2o_select`` logger), for where a bar cannot draw.

    For Ray workers and logs: ``[desc] done/total (pct) elapsed`` every
    ``interval`` s.
    """

    def __init__(self, total: int, desc: str, interval: float = 30.0) -> None:
        self.total, self.desc, self.interval = total, desc, interval
        self.n = 0
        self.t0 = self.last = time.perf_counter()

    def update(self, k: int = 1) -> None:
        """Count ``k`` more done; print the status line if ``interval`` seconds have passed."""
        self.n += k
        now = time.perf_counter()
        if now - self.last >= self.interval:
            self.last = now
            _log(
                f"[{self.desc}] {self.n}/{self.total} ({100 * self.n / max(1, self.total):.0f}%) "
                f"{now - self.t0:.0f} s"
            )

    def close(self) -> None:
        """Nothing to release (the tqdm interface)."""


def progress_bar(total: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar on an interactive stderr, periodic status lines otherwise, or None."""
    if not enabled:
        return None
    if not sys.stderr.isatty():
        return StatusLine(total, desc)
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, mininterval=1.0, leave=True)

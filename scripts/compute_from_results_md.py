"""Recover a report's compute record (``compute.json``) from its ``results.md``.

    python scripts/compute_from_results_md.py benchmarks/suite-small

For a report written before ``o2o experiment`` kept ``compute.json`` beside the page: the
page's Compute section is then the only record of what its banks cost, and the run folder
that held the markers is gone.  The page gives CPU hours to two decimals (so each cell is
known to +-18 s), the untimed task counts, and each bank's wall time but not its stages';
the record says so in each entry's ``source``.  Each bank's key is read from its copy in
``banks/``.  An existing ``compute.json`` is left alone (its figures are the exact ones).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from o2o_select.core.bank.jsonio import read_bank_json
from o2o_select.experiments.measured import (
    COMPUTE_FILE,
    COMPUTE_FORMAT,
    COMPUTE_STAGES,
    load_compute,
)

_CELL = re.compile(r"^(?:(untimed)|(-)|([0-9.]+)(?: \((\d+) of (\d+) untimed\))?)$")


def parse_cell(cell: str, tasks: int, where: str) -> dict[str, Any]:
    """One hours cell (``0.49``, ``0.49 (4 of 16 untimed)``, ``untimed``) as a spent record.

    ``tasks`` is the stage's task count, used where the cell does not give it.
    """
    m = _CELL.match(cell.strip())
    if m is None:
        raise SystemExit(f"{where}: cannot read the hours cell {cell!r}")
    if m.group(1):
        return {"cpu_s": 0.0, "wall_s": None, "timed": 0, "tasks": tasks}
    if m.group(2):
        return {"cpu_s": 0.0, "wall_s": None, "timed": 0, "tasks": 0}
    cpu = round(float(m.group(3)) * 3600, 3)  # hours to 2 decimals: no more digits are known
    if m.group(4):
        untimed, n = int(m.group(4)), int(m.group(5))
        return {"cpu_s": cpu, "wall_s": None, "timed": n - untimed, "tasks": n}
    return {"cpu_s": cpu, "wall_s": None, "timed": tasks, "tasks": tasks}


def from_page(report: Path) -> dict[str, Any]:
    """The compute record of ``report/results.md``'s Compute section."""
    page = report / "results.md"
    text = page.read_text().split("## Compute", 1)
    if len(text) != 2:
        raise SystemExit(f"{page}: no '## Compute' section")
    pairs: dict[str, Any] = {}
    datasets: dict[str, Any] = {}
    source = f"{page} (hours to 2 decimals; stage walls not on the page)"
    for line in text[1].splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0] not in ("bank", "---"):
            label = cells[0]
            bank = read_bank_json(report / "banks" / f"{label}.json.gz")
            n = len(bank["candidates"])
            stages = {
                k: parse_cell(c, 1 if k == "assemble" else n, f"{page}: {label}: {k}")
                for k, c in zip(COMPUTE_STAGES, cells[1:5], strict=True)
            }
            wall = None if cells[6] == "-" else round(float(cells[6]) * 3600, 3)
            pairs[label] = {
                "bank_key": bank["provenance"]["stage_keys"]["bank"],
                "stages": stages,
                "wall_s": wall,
                "source": source,
            }
        elif len(cells) == 2 and cells[0] not in ("datasets (env, seed)", "---"):
            datasets[cells[0]] = dict(parse_cell(cells[1], 1, f"{page}: {cells[0]}"))
    return {"format": COMPUTE_FORMAT, "pairs": pairs, "datasets": datasets}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path, help="a report folder (results.md, banks/)")
    args = ap.parse_args(argv)
    out = args.report / COMPUTE_FILE
    if out.exists():
        print(f"{out}: exists; left alone", file=sys.stderr)
        return 1
    out.write_text(json.dumps(from_page(args.report), indent=1) + "\n")
    load_compute(out)  # the record must read back as `o2o experiment` reads it
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

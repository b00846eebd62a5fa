"""Transcribe the paper's Tables 1 and 2 from its LaTeX source into JSON.

    python scripts/extract_paper_tables.py ../shared/paper.tex \
        -o src/o2o_select/experiments/paper_tables.json

The JSON is a citation (the paper's reported numbers), not a result of ours;
``o2o experiment`` prints it beside our tables.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

ENVS = {
    "hopper": "HopperBulletEnv-v0",
    "cheetah": "HalfCheetahBulletEnv-v0",
    "walker": "Walker2DBulletEnv-v0",
    "ant": "AntBulletEnv-v0",
}
COLS = ("ope", "best", "oe", "ft", "ours")
CELL = re.compile(r"(-?\d+(?:\.\d+)?)\s*\$\\pm\$\s*(\d+(?:\.\d+)?)")


def parse(tex: str) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for m in re.finditer(r"\\label\{table:(\d+)\}(.*?)\\end\{tabular\}", tex, re.S):
        budget = int(m.group(1)) * 1000
        env = None
        cells: dict[str, dict] = {}
        for line in m.group(2).splitlines():
            em = re.search(r"\\rotatebox\[origin=c\]\{90\}\{\\textsc\{(\w+)\}\}", line)
            if em:
                env = ENVS[em.group(1)]
            nums = CELL.findall(line)
            if len(nums) != len(COLS):
                continue
            dm = re.search(r"\\textsc\{\{\{([\w-]+)\}\}\}", line)
            if dm and env:
                row = f"{env}:{dm.group(1)}"
            elif "Overall Average" in line:
                row = "overall"
            elif "Average" in line and env:
                row = f"{env}:average"
            else:
                continue
            cells[row] = {c: [float(a), float(b)] for c, (a, b) in zip(COLS, nums, strict=True)}
        out[str(budget)] = cells
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("tex")
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args()
    tables = parse(open(a.tex).read())
    if sorted(tables) != ["160000", "320000"] or any(len(t) != 21 for t in tables.values()):
        print(
            f"error: {a.tex}: expected two tables of 21 rows, got "
            f"{ {k: len(v) for k, v in tables.items()} }",
            file=sys.stderr,
        )
        return 1
    doc = {
        "source": (
            "Bozkurt et al., L4DC 2026, Tables 1 (160K) and 2 (320K); mean ± s.d. over 4 seeds"
        ),
        "tables": tables,
    }
    with open(a.output, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

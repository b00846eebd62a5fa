#!/usr/bin/env bash
# The out-of-sample test of `recommended` (the gate, threshold fitted in
# benchmarks/results/strategy-cv/cv.json): only the committed real banks that the fit did not
# see (every bank under benchmarks/suite-small/banks/ not listed in cv.json's `banks`),
# replayed with recommended, OE, FT and Algorithm 1 at both budgets, 10 replay seeds, with
# bootstrap CIs and the probability of improvement over OE and FT.
# Writes benchmarks/results/gate-holdout/ (report.md, compare.json, banks.txt).
#   bash benchmarks/gate_holdout.sh      (about a minute per bank)
set -euo pipefail
cd "$(dirname "$0")/.."
O2O=${O2O:-.venv/bin/o2o}
PY=${PY:-.venv/bin/python}
OUT=benchmarks/results/gate-holdout
mapfile -t BANKS < <("$PY" - <<'PY'
import json
from pathlib import Path

seen = set(json.loads(Path("benchmarks/results/strategy-cv/cv.json").read_text())["banks"])
for bank in sorted(Path("benchmarks/suite-small/banks").glob("*.json.gz")):
    if bank.name not in seen:
        print(bank)
PY
)
if [ "${#BANKS[@]}" -eq 0 ]; then
  echo "gate_holdout: every committed bank was in the fit (cv.json); nothing held out" >&2
  exit 1
fi
rm -rf "$OUT"
"$O2O" compare "${BANKS[@]}" --budget 8000 16000 --seeds 10 \
  --strategies oe,ft,ours,recommended --baselines oe,ft --out "$OUT"
printf '%s\n' "${BANKS[@]}" > "$OUT/banks.txt"

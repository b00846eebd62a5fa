#!/usr/bin/env bash
# The dataset-quality gate against OE and FT on every committed real bank (the small suite's
# and Pendulum's), 10 replay seeds, both budgets, with rliable-style CIs and the probability
# of improvement over OE.  Writes benchmarks/results/gate-check/ (report.md, compare.json).
# The gate's threshold (0.1) was fixed before these banks were replayed (see gate.py); the
# Hopper random bank motivated it; benchmarks/RESULTS.md ("The dataset-quality gate") quotes
# report.md.   bash benchmarks/gate_check.sh      (about a minute)
set -euo pipefail
cd "$(dirname "$0")/.."
O2O=${O2O:-.venv/bin/o2o}
OUT=benchmarks/results/gate-check
rm -rf "$OUT"
"$O2O" compare benchmarks/suite-small/banks/*.json.gz \
  benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz \
  --budget 8000 16000 --seeds 10 --strategies oe,ft,gate --baselines oe,ft --out "$OUT"

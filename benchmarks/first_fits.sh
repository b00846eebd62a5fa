#!/usr/bin/env bash
# Issue 25's measurement: every `unfittable` mode of `ours` (and OPE, Best, OE, FT) on every
# committed real bank, ranked by the committed FQE (`ope`, every mode), by the true v_0 and by
# v_0 degraded to target rank correlations (legacy, last, last-raw); budgets 8K and 16K.
# Writes benchmarks/results/first-fits/ (README.md, summary.json, records.json.gz) for the 20
# suite banks and benchmarks/results/first-fits/pendulum/ for the Pendulum bank.
#   bash benchmarks/first_fits.sh
# Cost (measured): about 0.9 CPU-s per (bank, seed, ours mode) for both budgets, so SEEDS=2
# (the default: the run that made the committed page, on a shared 2-core machine) is about
# 3 CPU-min for `ope` (every mode) and 2.5 for each other ranking; STOP_AFTER seconds (3000)
# bound it: no ranking is started past it, and every finished one is kept.  The committed
# suite page was stopped by hand during its last ranking (v0@0#1): its README says so.
set -euo pipefail
cd "$(dirname "$0")/.."
# One BLAS thread: the AR-ARCH fits (so Algorithm 1's choices) differ in the last bits with more.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
SEEDS=${SEEDS:-2}
NOTE="Replay seeds restricted to ${SEEDS} (10 in the suite's tables) to fit a shared machine; one draw per ρ level unless listed twice."
"$PY" benchmarks/first_fits.py benchmarks/suite-small/banks/*.json.gz \
  --out benchmarks/results/first-fits --seeds "$SEEDS" --stop-after "${STOP_AFTER:-3000}" \
  --all-modes-for ope --note "$NOTE" \
  --rankings ope v0 'v0@0.6#0' 'v0@0.2#0' 'v0@-0.2#0' 'v0@0.8#0' 'v0@0.4#0' 'v0@0#0' \
  'v0@0.6#1' 'v0@0.2#1' 'v0@-0.2#1' 'v0@0.8#1' 'v0@0.4#1' 'v0@0#1' \
  ${LOG:+--log "$LOG"}
mkdir -p benchmarks/results/first-fits/pendulum
"$PY" benchmarks/first_fits.py benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz \
  --out benchmarks/results/first-fits/pendulum --seeds "${PENDULUM_SEEDS:-3}" --stop-after 900 \
  --all-modes-for ope --note "One bank, ${PENDULUM_SEEDS:-3} replay seeds (a saturated shared machine)." \
  --rankings ope v0 'v0@0.6#0' 'v0@0.2#0' \
  ${LOG:+--log "$LOG"}

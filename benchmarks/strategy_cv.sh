#!/usr/bin/env bash
# The strategy evidence on every committed real bank: the small suite's banks and the Pendulum
# bank, settings by leave-one-env-out CV, 10 replay seeds.  Writes benchmarks/results/strategy-cv/.
#   bash benchmarks/strategy_cv.sh   (~165 CPU-minutes for 21 banks the first time; then only new or
#                                    changed banks are replayed, ~3-8 CPU-minutes each)
set -euo pipefail
cd "$(dirname "$0")/.."
# One BLAS thread: the AR-ARCH fits (so Algorithm 1's choices) differ in the last bits with more.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
"$PY" benchmarks/strategy_cv.py benchmarks/suite-small/banks/*.json.gz \
  benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz --seeds 10 --out benchmarks/results/strategy-cv

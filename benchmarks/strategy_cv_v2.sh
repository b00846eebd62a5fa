#!/usr/bin/env bash
# The strategy evidence on suite v2's banks (FQE-bounded ranking): settings by leave-one-env-out
# CV, 10 replay seeds, as benchmarks/strategy_cv.sh does for v1 (needs banks of two envs or more).
# Writes benchmarks/results/strategy-cv-v2/.  About 8 CPU-minutes per new bank; a bank's
# replays are reused while its file, the settings and the code are unchanged.
#   bash benchmarks/strategy_cv_v2.sh
set -euo pipefail
cd "$(dirname "$0")/.."
# One BLAS thread: the AR-ARCH fits (so Algorithm 1's choices) differ in the last bits with more.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
"$PY" benchmarks/strategy_cv.py benchmarks/suite-v2/banks/*.json.gz --seeds 10 \
  --out benchmarks/results/strategy-cv-v2

#!/usr/bin/env bash
# Build suite v2 (configs/small.toml: FQE-bounded OPE, every estimate recorded, dataset and pool
# kept) in rounds so the suite is useful at every stop: round 1 builds every pair with seed 0,
# round 2 seed 1, and further rounds further seeds; cheapest envs first within a round; one
# pair at a time, the report folder (banks, tables, figures, results.md) refreshed after each.
# Resumable: rerun after an interruption; finished stages are reused (content-keyed).
#   bash benchmarks/suite_v2.sh [RUN_DIR] [REPORT_DIR] [SEEDS]     (~1 CPU-h per pair, plus a
#   behaviour SAC per env and seed: `o2o experiment configs/small.toml --plan` says how much)
# Each finished pair's dataset and pretrained pool go to REPORT/kept (o2o experiment --keep).
# A pair whose bank is already in REPORT/banks is skipped (run folders do not outlive a machine,
# the report does; FORCE=1 rebuilds it). A build made elsewhere lands with suite_v2_land.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:-runs/suite-v2}
REPORT=${2:-benchmarks/suite-v2}
SEEDS=${3:-"0 1"}
O2O=${O2O:-.venv/bin/o2o}
CFG=configs/small.toml
export OMP_NUM_THREADS=1
# Cheapest first: Hopper and Walker episodes end early; HalfCheetah's never do; Ant's SAC is 4x.
ENVS="HopperBulletEnv-v0 Walker2DBulletEnv-v0 HalfCheetahBulletEnv-v0 AntBulletEnv-v0"
KINDS="random medium-replay medium-expert medium"
for seed in $SEEDS; do
  for env in $ENVS; do
    for kind in $KINDS; do
      if [ -z "${FORCE:-}" ] && [ -f "$REPORT/banks/$env-$kind-s$seed.json.gz" ]; then
        echo "[suite-v2] $env:$kind:$seed: its bank is in $REPORT/banks; skipped" >&2
        continue
      fi
      "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "$env:$kind:$seed" \
        --report "$REPORT" --keep "$REPORT/kept" \
        || echo "[suite-v2] $env:$kind:$seed failed; going on" >&2
    done
  done
done

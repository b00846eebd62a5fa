#!/usr/bin/env bash
# Build the small benchmark suite (configs/small.toml) pair by pair, so banks land one at a
# time, and refresh benchmarks/suite-small/ (banks, tables, figures, results.md) after each.
# Resumable: rerun after an interruption; finished stages are reused (content-keyed).
#   bash benchmarks/suite_small.sh [RUN_DIR] [REPORT_DIR]     (~8 h on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:-runs/suite-small}
REPORT=${2:-benchmarks/suite-small}
O2O=${O2O:-.venv/bin/o2o}
CFG=configs/small.toml
# Seed-0 datasets first (one behaviour SAC per env, two at a time).
"$O2O" experiment "$CFG" --out "$RUN" --workers 2 --until dataset \
  $(for e in HopperBulletEnv-v0 HalfCheetahBulletEnv-v0 Walker2DBulletEnv-v0 AntBulletEnv-v0; do
      echo --only "$e:medium:0"; done)
# Then one pair at a time: kinds in the order medium, medium-expert, medium-replay, random
# (every env early), then the second seeds.
for kind in medium medium-expert medium-replay random; do
  for env in HopperBulletEnv-v0 HalfCheetahBulletEnv-v0 Walker2DBulletEnv-v0 AntBulletEnv-v0; do
    "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "$env:$kind:0" --report "$REPORT" \
      || echo "[suite] $env:$kind:0 failed; going on" >&2
  done
done
for env in HopperBulletEnv-v0 HalfCheetahBulletEnv-v0 Walker2DBulletEnv-v0 AntBulletEnv-v0; do
  "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "$env:medium:1" --report "$REPORT" \
    || echo "[suite] $env:medium:1 failed; going on" >&2
done

#!/usr/bin/env bash
# Build suite v1, the small benchmark suite as it was (configs/small-v1.toml; history: suite v2
# is benchmarks/suite_v2.sh) pair by pair, so banks land one at a
# time, and refresh the report folder (banks, tables, figures, results.md) after each.
# Resumable: rerun after an interruption; finished stages are reused (content-keyed).
#   bash benchmarks/suite_small.sh [RUN_DIR] [REPORT_DIR]     (~8 h on 2 cores)
# Every finished pair's dataset and pretrained pool are kept in REPORT/kept (o2o experiment
# --keep), so a new OPE can be attached to its bank later without a rebuild.
# Ant's dataset (a 200K-step behaviour SAC) is made first in a process of its own beside the
# other pairs, which come before Ant's (so the two never build the same stage).
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:-runs/suite-small}
REPORT=${2:-benchmarks/suite-small}
O2O=${O2O:-.venv/bin/o2o}
CFG=configs/small-v1.toml
ENVS="HopperBulletEnv-v0 HalfCheetahBulletEnv-v0 Walker2DBulletEnv-v0"
OMP_NUM_THREADS=1 "$O2O" experiment "$CFG" --out "$RUN" --workers 1 --until dataset \
  --only AntBulletEnv-v0:medium:0 --report "$RUN/report-ant-dataset" > "$RUN.ant-dataset.log" 2>&1 &
ANT=$!
"$O2O" experiment "$CFG" --out "$RUN" --workers 1 --until dataset \
  $(for e in $ENVS; do echo --only "$e:medium:0"; done) --report "$REPORT"
for kind in medium medium-expert medium-replay random; do
  for env in $ENVS; do
    "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "$env:$kind:0" --report "$REPORT" --keep "$REPORT/kept" \
      || echo "[suite] $env:$kind:0 failed; going on" >&2
  done
done
wait "$ANT" || echo "[suite] Ant's dataset failed; see $RUN.ant-dataset.log" >&2
for kind in medium medium-expert medium-replay random; do
  "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "AntBulletEnv-v0:$kind:0" --report "$REPORT" --keep "$REPORT/kept" \
    || echo "[suite] AntBulletEnv-v0:$kind:0 failed; going on" >&2
done
for env in $ENVS AntBulletEnv-v0; do
  "$O2O" experiment "$CFG" --out "$RUN" --workers 2 --only "$env:medium:1" --report "$REPORT" --keep "$REPORT/kept" \
    || echo "[suite] $env:medium:1 failed; going on" >&2
done

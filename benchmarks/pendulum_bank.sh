#!/usr/bin/env bash
# A real (small) curve bank: Pendulum-v1, the paper's 16-candidate grid with
# [64, 64] networks, every candidate fine-tuned 16 iterations of 1K transitions
# and evaluated for 10 episodes at every checkpoint; then the paper's tables on
# it.  Resumable: rerun the same command after an interruption.
#   bash benchmarks/pendulum_bank.sh [OUT_DIR]      (about 20 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/pendulum-bank}
O2O=${O2O:-.venv/bin/o2o}
mkdir -p "$OUT"
[ -f "$OUT/medium.hdf5" ] || "$O2O" dataset make Pendulum-v1 medium -n 10000 --sac-steps 6000 \
  --hidden 64,64 -o "$OUT/medium.hdf5"
"$O2O" bank build --env Pendulum-v1 --dataset "$OUT/medium.hdf5" -J 16 -M 10 --hidden 64,64 \
  --batch-size 64 --pretrain-steps 1500 --ope-steps 1000 --finetune-steps 1000 --eval-steps 1000 \
  --workers 2 --out "$OUT/run" -o "$OUT/Pendulum-v1-medium-s0.json.gz"
"$O2O" bank validate "$OUT/Pendulum-v1-medium-s0.json.gz" --budget 16000
"$O2O" plot "$OUT/Pendulum-v1-medium-s0.json.gz" -o "$OUT/Pendulum-v1-medium-s0.png"
"$O2O" replay "$OUT/Pendulum-v1-medium-s0.json.gz" --budget 8000 16000 --seeds 20 \
  --strategies ope best oe ft ours ours-explore --json "$OUT/replay.json"

#!/usr/bin/env bash
# Land banks built elsewhere into benchmarks/suite-v2: copy each bank, its figure and its kept
# dataset and pool from a build's report folder, merge what they cost into compute.json, then
# remake the page, tables and sensitivity from the banks here (no run folder: --report-only).
#   bash benchmarks/suite_v2_land.sh BUILD_REPORT LABEL [LABEL ...]
# LABEL is ENV-KIND-sSEED, e.g. HopperBulletEnv-v0-medium-s1 (the bank's file name).
# BUILD_REPORT is the --report folder of a build (benchmarks/suite_v2.sh's second argument).
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 BUILD_REPORT LABEL [LABEL ...]" >&2; exit 2; }
[ -d "$1" ] || { echo "land: $1: no such report folder" >&2; exit 1; }
SRC=$(cd "$1" && pwd); shift
cd "$(dirname "$0")/.."
DST=benchmarks/suite-v2
O2O=${O2O:-.venv/bin/o2o}
PY=${PY:-.venv/bin/python}
export OMP_NUM_THREADS=1
for label in "$@"; do
  for f in "banks/$label.json.gz" "figures/$label.png" "kept/$label/kept.json"; do
    [ -f "$SRC/$f" ] || { echo "land: $SRC/$f: missing (is $label finished there?)" >&2; exit 1; }
  done
done
# Each label must be a pair of the suite's config (so no other path reaches the rm -rf below).
# compute.json maps bank labels to measured cost: take the landed banks' entries (and their
# datasets') from the build's copy, nothing else it holds.
"$PY" - configs/small.toml "$SRC/compute.json" "$DST/compute.json" "$@" <<'PY'
import json
import sys
from pathlib import Path

from o2o_select.core.errors import O2OError
from o2o_select.experiments.expconfig import load_config
from o2o_select.experiments.measured import dataset_entry, load_compute, merge_compute
from o2o_select.experiments.pipeline import select_pairs

cfg_path, src, dst = (Path(a) for a in sys.argv[1:4])
labels = sys.argv[4:]
try:
    suite = {p.label: p for p in select_pairs(load_config(cfg_path), None)}
    built, kept = load_compute(src), load_compute(dst)
except O2OError as e:  # one line naming the file and field, not a traceback
    sys.exit(f"land: {e}")
for x in labels:
    if x not in suite:
        sys.exit(f"land: {x}: not a bank of {cfg_path} (ENV-KIND-sSEED)")
    if x not in built["pairs"]:
        sys.exit(f"land: {src}: pairs.{x}: no measured cost for this bank")
datasets = {dataset_entry(suite[x].env, suite[x].seed) for x in labels}
fresh = {
    "pairs": {x: built["pairs"][x] for x in labels},
    "datasets": {k: v for k, v in built["datasets"].items() if k in datasets},
}
dst.write_text(json.dumps(merge_compute(kept, fresh), indent=1) + "\n")
PY
for label in "$@"; do
  cp "$SRC/banks/$label.json.gz" "$DST/banks/"
  cp "$SRC/figures/$label.png" "$DST/figures/"
  rm -rf "$DST/kept/$label"
  cp -r "$SRC/kept/$label" "$DST/kept/"
done
empty=$(mktemp -d)
trap 'rm -rf "$empty"' EXIT
"$O2O" experiment configs/small.toml --out "$empty" --report-only --report "$DST" --quiet

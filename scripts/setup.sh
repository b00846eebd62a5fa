#!/usr/bin/env bash
# Set up ./.venv with o2o-select and everything it needs (idempotent).
#   bash scripts/setup.sh          # package + RL backend + Ray + plots + dev tools
# Every package is installed at the exact version in constraints.txt (made by
# scripts/lock.sh; the versions the tests passed with).  CONSTRAINTS=other.txt uses
# another file, CONSTRAINTS= (empty) none: then pip picks the newest pyproject allows.
# torch is pinned to the CPU build here, not in pyproject: a plain "torch"
# requirement would pull a multi-gigabyte CUDA build.  Override with TORCH_SPEC.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
CONSTRAINTS=${CONSTRAINTS-constraints.txt}
pin=()
if [ -n "$CONSTRAINTS" ]; then
  [ -f "$CONSTRAINTS" ] || { echo "setup: no constraints file $CONSTRAINTS (make it: bash scripts/lock.sh)" >&2; exit 1; }
  pin=(-c "$CONSTRAINTS")
fi
# constraints.txt was locked on Python 3.11: another version may lack a wheel it pins.
if [ -n "$CONSTRAINTS" ] && ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "setup: $CONSTRAINTS was locked on Python 3.11, $PY is $("$PY" -V 2>&1); set PYTHON=python3.11, or CONSTRAINTS= to let pip choose" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip >/dev/null
python -m pip install -q ${pin[@]+"${pin[@]}"} "${TORCH_SPEC:-torch==2.13.0}"
python -m pip install -q ${pin[@]+"${pin[@]}"} -e ".[all,dev]"
echo "setup: .venv ready (${CONSTRAINTS:-no constraints}; $(python -c 'import o2o_select, torch; from o2o_select.rl.datasets import import_d3rlpy; d3rlpy = import_d3rlpy(); print("o2o-select", o2o_select.__version__, "torch", torch.__version__, "d3rlpy", d3rlpy.__version__)'))" >&2

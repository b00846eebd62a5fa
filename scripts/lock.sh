#!/usr/bin/env bash
# Write constraints.txt: the exact version of every package `scripts/setup.sh` installs,
# resolved in a clean temporary venv (torch first, then ".[all,dev]").  setup.sh, and so CI,
# installs with `pip install -c constraints.txt`, so a fresh set-up gets what the tests ran with.
#   bash scripts/lock.sh       # then: rm -rf .venv && bash scripts/setup.sh && the tests; commit
# torch itself stays out of the file (setup.sh pins it, TORCH_SPEC overrides); its
# dependencies (sympy, networkx, ...) stay in.  The lock is for this Python version and platform.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH=${TORCH_SPEC:-torch==2.13.0}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
vpy="$tmp/venv/bin/python"
"$vpy" -m pip install -q --upgrade pip >/dev/null
"$vpy" -m pip install -q "$TORCH"
"$vpy" -m pip install -q -e ".[all,dev]"
"$vpy" -m pip check
{
  echo "# Exact versions of everything scripts/setup.sh installs; the test suite passed with these."
  echo "# Made by scripts/lock.sh: a clean venv, pip install \"$TORCH\", then pip install -e \".[all,dev]\","
  echo "# then pip freeze --exclude-editable without torch (setup.sh pins torch; TORCH_SPEC overrides)."
  echo "# $("$vpy" -c 'import platform, sys; print("Python", sys.version.split()[0], "on", sys.platform, platform.machine())'), $(date -u +%Y-%m-%d)."
  echo "# To update: bash scripts/lock.sh, rm -rf .venv && bash scripts/setup.sh, run the tests, commit."
  "$vpy" -m pip freeze --exclude-editable | grep -viE '^torch( |=|@)'
} > constraints.txt.tmp
mv constraints.txt.tmp constraints.txt
echo "lock: wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)" >&2

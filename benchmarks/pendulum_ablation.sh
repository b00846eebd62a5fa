#!/usr/bin/env bash
# Algorithm 1's settings on the real Pendulum bank (benchmarks/pendulum_bank.sh):
# overall normalised score of `ours` at budgets 8K and 16K, 20 replay seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
O2O=${O2O:-.venv/bin/o2o}
B=${1:-benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz}
echo "| ours settings | N = 8,000 | N = 16,000 |"
echo "|---|---|---|"
for opt in "" "--pseudo-obs 1" "--pseudo-obs 2" "--pseudo-obs 10" "--model ar2-const" \
           "--model ar0-const" "--model ar2-garch11" "--quantile 75" "--max-root inf"; do
  # shellcheck disable=SC2086
  cells=$("$O2O" replay "$B" --budget 8000 16000 --seeds 20 --strategies ours $opt 2>/dev/null \
          | grep "Overall Average" | sed -E 's/.*\| \**\*([^*]+)\*\** \|$/\1/' | paste -sd'|' -)
  echo "| ${opt:-paper defaults} | ${cells//|/ | } |"
done

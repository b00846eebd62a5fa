#!/usr/bin/env bash
# Algorithm 1's settings on the real Pendulum bank (benchmarks/pendulum_bank.sh):
# overall normalised score of `ours` at budgets 8K and 16K, 20 replay seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
O2O=${O2O:-.venv/bin/o2o}
B=${1:-benchmarks/results/pendulum-bank/Pendulum-v1-medium-s0.json.gz}
echo "| ours settings | N = 8,000 | N = 16,000 |"
echo "|---|---|---|"
# "--unfittable legacy": the default before issue 25 (a first pick's jump from the
# pseudo-observations keeps its max-UCB above v_B); the last two rows rank by the critic.
for opt in "" "--unfittable legacy" "--pseudo-obs 1" "--pseudo-obs 2" "--pseudo-obs 10" \
           "--model ar2-const" "--model ar0-const" "--model ar2-garch11" "--quantile 75" \
           "--max-root inf" "--ope-field critic" "--ope-field critic --unfittable legacy"; do
  # shellcheck disable=SC2086
  cells=$("$O2O" replay "$B" --budget 8000 16000 --seeds 20 --strategies ours $opt 2>/dev/null \
          | grep "Overall Average" | sed -E 's/.*\| \**\*([^*]+)\*\** \|$/\1/' | paste -sd'|' -)
  echo "| ${opt:-paper defaults} | ${cells//|/ | } |"
done
echo
echo "Ranking by the candidates' own critic instead of FQE (--ope-field critic), all strategies:"
echo
"$O2O" replay "$B" --budget 8000 16000 --seeds 20 --strategies ope best oe ft ours ours-explore \
  --ope-field critic 2>/dev/null
echo "Spearman rank correlation of each estimate with the true pretrained value v_0 and with v_16:"
"${PYTHON:-.venv/bin/python}" - "$B" <<'PY'
import sys
import numpy as np
from o2o_select.core.bank import load_bank
b = load_bank(sys.argv[1]); v = b.values()
def rho(x, y):
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    return float(np.corrcoef(rx, ry)[0, 1])
for f in ("fqe", "critic"):
    x = [c.extra[f] for c in b.candidates]
    print(f"  {f:6s}  v_0: {rho(x, v[:, 0]):+.2f}   v_16: {rho(x, v[:, 16]):+.2f}")
PY

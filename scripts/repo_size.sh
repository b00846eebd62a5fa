#!/usr/bin/env bash
# How big a clone of this repository is, and what a kept suite-v2 pair adds (issue 23, item 1).
#   bash scripts/repo_size.sh [REPO]      (default: this checkout; prints a small report)
# A fresh `git clone --no-local` (a real pack, as a user's clone gets) is measured with du;
# each kept pair's share of git's objects with `git cat-file --batch-check`.
set -euo pipefail
REPO=$(cd "${1:-$(dirname "$0")/..}" && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
git clone -q --no-local "$REPO" "$tmp/clone"
cd "$tmp/clone"
mb() { awk -v b="$1" 'BEGIN { printf "%.1f MB", b / 1e6 }'; }
bytes() { du -sb "$@" | awk '{ s += $1 } END { print s }'; }
echo "# bash scripts/repo_size.sh  (at $(git rev-parse --short HEAD), $(date -u +%Y-%m-%d))"
echo "clone: $(mb "$(bytes .)") in all; git history (.git): $(mb "$(bytes .git)"); benchmarks/: $(mb "$(bytes benchmarks)")"
echo
echo "| kept suite-v2 pair | work tree | git objects (compressed) |"
echo "|---|---|---|"
for d in benchmarks/suite-v2/kept/*/; do
  name=$(basename "$d")
  objs=$(git ls-tree -r HEAD "$d" | awk '{ print $3 }' | git cat-file --batch-check='%(objectsize:disk)' | awk '{ s += $1 } END { print s }')
  echo "| $name | $(mb "$(bytes "$d")") | $(mb "$objs") |"
done

#!/usr/bin/env bash
# Run `CI=true bash .ci/run` three times in a fresh clone of this repository while
# `vfkit study --operators 6 --trials 5 --jobs 2` runs in a loop beside it (a loaded CI
# machine). Prints each run's exit code and last line.   Usage: benchmarks/ci_under_load.sh
set -u
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
git clone -q "$repo" "$work/clone"
stop="$work/stop"
( while [ ! -f "$stop" ]; do "$repo/.venv/bin/vfkit" study --operators 6 --trials 5 --jobs 2 \
    --out "$work/load" > /dev/null 2>&1; done ) &
load=$!
for i in 1 2 3; do
  (cd "$work/clone" && git clean -qfdx && CI=true bash .ci/run > "$work/run_$i.log" 2>&1)
  echo "run $i: exit $? - $(tail -1 "$work/run_$i.log")"
done
touch "$stop"
wait "$load"
echo "logs in $work"

#!/usr/bin/env bash
# Whole training runs on 1 and 2 threads side by side (docs/benchmarks.md): one run of BASE
# steps without frequent evaluations, then copies of it resumed for LEARN more steps on each
# thread count in ORDER; prints wall-clock steps/s and the final digest of each (the digests
# must all be equal).
#
#   bash scripts/threads-sbs.sh [ENV] [BASE] [LEARN] [ORDER]
#   e.g. bash scripts/threads-sbs.sh SafeAntMazeC 3000 3000 "1 2 2 1 1 2"
#
# ITES_BIN: an `ites` binary to use instead of building one.
set -euo pipefail
cd "$(dirname "$0")/.."
env=${1:-SafeAntMazeC} base=${2:-3000} learn=${3:-3000} order=${4:-"1 2 2 1 1 2"}
bin="${ITES_BIN:-}"
if [[ -z "$bin" ]]; then
  cargo build --release -q -p ites-cli
  bin=target/release/ites
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$bin" train --env "$env" --algo ites --seed 0 --steps "$base" --out "$work/base" --quiet \
  --eval-every 1000000000 --eval-episodes 1 >/dev/null
for t in $order; do
  rm -rf "$work/run"
  cp -r "$work/base" "$work/run"
  a=$(date +%s.%N)
  "$bin" train --resume "$work/run" --steps $((base + learn)) --threads "$t" --quiet >/dev/null
  b=$(date +%s.%N)
  python3 - "$t" "$a" "$b" "$learn" "$work/run/summary.json" <<'PY'
import json, sys
t, a, b, n, summary = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
print(f"threads {t}: {b - a:.1f} s, {n / (b - a):.1f} steps/s, digest {json.load(open(summary))['digest']}")
PY
done

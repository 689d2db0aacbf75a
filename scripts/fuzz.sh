#!/usr/bin/env bash
# Runs every fuzz target of fuzz/ for SECONDS seconds each (default 30) with a fixed seed,
# starting from its committed corpus and regression inputs; fails on any crash, leak,
# timeout or out-of-memory. New inputs go to a temporary folder, never into fuzz/corpus.
#
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]
#
# Installs the pinned cargo-fuzz if it is missing. With a nightly toolchain the targets are
# built with AddressSanitizer (`cargo +nightly fuzz`); without one, on stable with
# `--sanitizer none`. A crash leaves its input in fuzz/artifacts/<target>/; docs/fuzzing.md
# says how to reproduce, minimise and keep it as a regression case.
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-30}"
shift || true
targets=("$@")
if [[ ${#targets[@]} -eq 0 ]]; then
  targets=(safety abi config env_step checkpoint recording)
fi
want=0.13.2
if [[ "$(cargo fuzz --version 2>/dev/null | awk '{print $2}' || true)" != "$want" ]]; then
  cargo install cargo-fuzz --version "$want" --locked
fi
if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  toolchain=(+nightly)
  sanitizer=address
else
  toolchain=()
  sanitizer=none
fi
# 16 codegen units: a build of a few minutes on 2 cores instead of many.
flags=(--sanitizer "$sanitizer" --codegen-units 16)
echo "fuzz: cargo ${toolchain[*]} fuzz, sanitizer $sanitizer, ${secs} s per target"
(cd fuzz && cargo "${toolchain[@]}" fuzz build "${flags[@]}")
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for t in "${targets[@]}"; do
  dirs=("$work/$t")
  mkdir -p "$work/$t"
  for d in "fuzz/corpus/$t" "fuzz/regressions/$t"; do
    if [[ -d "$d" ]]; then dirs+=("$PWD/$d"); fi
  done
  echo "== fuzz $t (${secs} s)"
  log="$work/$t.log"
  status=0
  (cd fuzz && cargo "${toolchain[@]}" fuzz run "${flags[@]}" "$t" "${dirs[@]}" -- \
    -seed=1 -max_total_time="$secs" -max_len=4096 -len_control=0 -timeout=30 \
    -rss_limit_mb=2048 -print_final_stats=1) \
    >"$log" 2>&1 || status=$?
  grep -E '^(#[0-9]+ +(INITED|DONE)|stat::(number_of_executed_units|average_exec_per_sec|new_units_added|peak_rss_mb)|INFO: seed)' "$log" || true
  if [[ $status -ne 0 ]]; then
    tail -n 60 "$log" >&2
    echo "fuzz $t: failed (exit $status); the input is in fuzz/artifacts/$t/" >&2
    exit 1
  fi
done
echo "fuzz: no crash in ${#targets[@]} targets"

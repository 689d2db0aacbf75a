#!/usr/bin/env bash
# Runs every fuzz target of fuzz/ for SECONDS seconds each (default 30) with a fixed seed,
# starting from its committed corpus and regression inputs; fails on any crash, leak,
# timeout or out-of-memory. New inputs go to a temporary folder, never into fuzz/corpus.
#
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]
#
# Two builds (docs/fuzzing.md):
# - `ITES_FUZZ_SANITIZER=address` (the default where a nightly toolchain is installed):
#   AddressSanitizer on nightly, the kernel at opt-level 1 (fuzz/Cargo.toml). Finds memory
#   errors; slow (tens of inputs per second).
# - `ITES_FUZZ_SANITIZER=none` (the default on stable alone): no sanitizer, everything at
#   opt-level 3, and no comparison tracing (`--no-trace-compares`: a build of its own in
#   fuzz/target-fast). Finds broken properties 10-60 times faster per second of fuzzing:
#   without a sanitizer, the traced comparisons in the loops of nalgebra, rapier and the
#   kernel's checksums were most of the time.
#
# `ITES_FUZZ_KEEP=DIR` keeps the new inputs of each target in DIR/<target> (a long run to
# minimise into the corpus afterwards, or to resume: a second run reads the folder first).
#
# Installs the pinned cargo-fuzz if it is missing. A crash leaves its input in
# fuzz/artifacts/<target>/; docs/fuzzing.md says how to reproduce, minimise and keep it as a
# regression case. Each target's last line is a row of the measurement table of
# docs/fuzzing.md: execs/s, executions, edges, features, corpus units, peak RSS.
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
sanitizer="${ITES_FUZZ_SANITIZER:-}"
if [[ -z "$sanitizer" ]]; then
  if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then sanitizer=address; else sanitizer=none; fi
fi
case "$sanitizer" in
  address)
    toolchain=(+nightly)
    target_dir=target
    extra=()
    ;;
  none)
    toolchain=()
    target_dir=target-fast
    extra=(--no-trace-compares)
    # After the profile's opt-level 1 for the kernel (which AddressSanitizer needs to build in
    # the machine's memory): the last -C opt-level wins.
    export RUSTFLAGS="${RUSTFLAGS:-} -Copt-level=3"
    ;;
  *)
    echo "fuzz: ITES_FUZZ_SANITIZER is address or none, not '$sanitizer'" >&2
    exit 2
    ;;
esac
# 16 codegen units: a build of a few minutes on 2 cores instead of many.
flags=(--sanitizer "$sanitizer" --codegen-units 16 --target-dir "$target_dir" "${extra[@]}")
echo "fuzz: cargo ${toolchain[*]} fuzz, sanitizer $sanitizer, ${secs} s per target"
(cd fuzz && cargo "${toolchain[@]}" fuzz build "${flags[@]}")
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# libFuzzer's final statistic $1 of the current run's log, and field $1 of its last status line.
final_stat() { grep -E "^stat::$1:" "$log" | awk '{print $2}'; }
field() { grep -oE "$1: [0-9]+" <<<"$last" | awk '{print $2}'; }
for t in "${targets[@]}"; do
  out="$work/$t"
  if [[ -n "${ITES_FUZZ_KEEP:-}" ]]; then
    out="$(realpath -m "$ITES_FUZZ_KEEP")/$t"
  fi
  mkdir -p "$out"
  dirs=("$out")
  for d in "fuzz/corpus/$t" "fuzz/regressions/$t"; do
    if [[ -d "$d" ]]; then dirs+=("$PWD/$d"); fi
  done
  echo "== fuzz $t (${secs} s)"
  log="$work/$t.log"
  status=0
  (cd fuzz && cargo "${toolchain[@]}" fuzz run "${flags[@]}" "$t" "${dirs[@]}" -- \
    -seed=1 -max_total_time="$secs" -max_len=4096 -len_control=0 -timeout=30 \
    -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1) \
    >"$log" 2>&1 || status=$?
  grep -E '^(#[0-9]+[[:space:]]+(INITED|DONE)|stat::(number_of_executed_units|average_exec_per_sec|new_units_added|peak_rss_mb)|INFO: seed)' "$log" || true
  if [[ $status -ne 0 ]]; then
    tail -n 60 "$log" >&2
    echo "fuzz $t: failed (exit $status); the input is in fuzz/artifacts/$t/" >&2
    exit 1
  fi
  last="$(grep -E '^#[0-9]+' "$log" | tail -n 1)"
  echo "| \`$t\` | $(final_stat average_exec_per_sec) | $(final_stat number_of_executed_units) | $(field cov) | $(field ft) | $(field corp) | $(final_stat peak_rss_mb) MB | 0 |"
done
echo "fuzz: no crash in ${#targets[@]} targets"

#!/usr/bin/env bash
# One long run of one fuzz target on every core: the fast build (no sanitizer, no comparison
# tracing, opt-level 3; scripts/fuzz.sh makes it), one libFuzzer run with a worker per core
# sharing one output folder, from the committed corpus and regressions, until the workers
# have made EXECS executions between them; then its row of the table of docs/fuzzing.md.
#
#   bash scripts/fuzz-long.sh TARGET EXECS RUNDIR [--merge]
#
# RUNDIR (made if missing; outside the repository, it grows to tens of MB) gets the binary
# the run used (`bin/`: a rebuild during the run does not change it), the workers' logs
# (`fuzz-<i>.log`), the new inputs (`out/`) and any crash (`crash-…`, `timeout-…`,
# `oom-…`). `--merge` afterwards replaces fuzz/corpus/TARGET by the edge set cover of it and
# of the run's inputs (docs/fuzzing.md); the replay test then runs the new corpus. The
# workers run at `nice 19`: other work on the machine slows the run, never the reverse. Do
# not pause a run (libFuzzer's per-input timeout counts wall-clock time). `ITES_FUZZ_WORKERS`
# changes the number of workers (default: the number of cores).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ $# -lt 3 ]]; then
  echo "usage: bash scripts/fuzz-long.sh TARGET EXECS RUNDIR [--merge]" >&2
  exit 2
fi
t="$1" execs="$2" run="$(realpath -m "$3")" merge="${4:-}"
repo="$PWD"
workers="${ITES_FUZZ_WORKERS:-$(nproc)}"
ITES_FUZZ_SANITIZER=none bash scripts/fuzz.sh 1 "$t" >/dev/null
mkdir -p "$run/bin" "$run/out"
cp "fuzz/target-fast/x86_64-unknown-linux-gnu/release/$t" "$run/bin/$t"
git rev-parse HEAD >"$run/bin/commit"
dirs=("$run/out")
for d in "fuzz/corpus/$t" "fuzz/regressions/$t"; do
  if [[ -d "$d" ]]; then dirs+=("$repo/$d"); fi
done
echo "fuzz-long: $t, $workers workers, $execs executions in all, in $run (started $(date -u +%FT%TZ))"
start=$(date +%s)
status=0
(cd "$run" && nice -n 19 "$run/bin/$t" -jobs="$workers" -workers="$workers" "${dirs[@]}" \
  -seed=1 -max_len=4096 -len_control=0 -timeout=30 -rss_limit_mb=2048 -malloc_limit_mb=2048 \
  -print_final_stats=1 -runs=$(((execs + workers - 1) / workers))) >"$run/driver.log" 2>&1 || status=$?
secs=$(($(date +%s) - start))
crashes=$(find "$run" -maxdepth 1 \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) | wc -l)
total=0 rates=() rss=0
for log in "$run"/fuzz-*.log; do
  n=$(grep -E '^stat::number_of_executed_units:' "$log" | awk '{print $2}')
  total=$((total + ${n:-0}))
  rates+=("$(grep -E '^stat::average_exec_per_sec:' "$log" | awk '{print $2}')")
  r=$(grep -E '^stat::peak_rss_mb:' "$log" | awk '{print $2}')
  if [[ ${r:-0} -gt $rss ]]; then rss=$r; fi
done
last="$(grep -E '^#[0-9]+' "$run/fuzz-0.log" | tail -n 1)"
field() { grep -oE "$1: [0-9]+" <<<"$last" | awk '{print $2}'; }
echo "| \`$t\` ($workers workers) | $(IFS=+; echo "${rates[*]}" | sed 's/+/ + /g') | $total in $secs s | $(field cov) | $(field ft) | $(field corp) | $rss MB | $crashes |"
if [[ $status -ne 0 || $crashes -ne 0 ]]; then
  echo "fuzz-long: $t stopped with status $status and $crashes crash files in $run" >&2
  exit 1
fi
if [[ "$merge" == "--merge" ]]; then
  cover="$run/cover"
  rm -rf "$cover" && mkdir -p "$cover"
  "$run/bin/$t" -set_cover_merge=1 -use_counters=0 -use_cmp=0 "$cover" "$repo/fuzz/corpus/$t" "$run/out" \
    >"$run/merge.log" 2>&1
  git rm -rq "fuzz/corpus/$t"
  mkdir -p "fuzz/corpus/$t"
  cp "$cover"/* "fuzz/corpus/$t/"
  git add "fuzz/corpus/$t"
  echo "fuzz-long: fuzz/corpus/$t is the set cover: $(find "fuzz/corpus/$t" -type f | wc -l) files ($(grep -E 'MERGE-OUTER: [0-9]+ new files' "$run/merge.log" | tail -n 1))"
fi

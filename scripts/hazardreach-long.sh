#!/usr/bin/env bash
# The long-budget HazardReach check (docs/results.md, "The learning test's task"): ITES and HRAC
# with the `small` preset for 40 000 steps on seeds 1-3, evaluated every 2 500 steps, two runs at
# a time. Prints, per run and per method, the episode-weighted success rate and episode cost of
# the evaluations in the last 40 % of training (steps >= 24 000), and whether the check holds:
# success >= 0.8 for every run, ITES's cost within d = 2, HRAC's clearly above it.
#
#   bash scripts/hazardreach-long.sh [OUT_DIR] [-- extra `ites train` arguments, e.g. --set k=v]
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-runs/hazardreach-long}"
shift || true
[[ "${1:-}" == "--" ]] && shift
extra=("$@")
# ITES_BIN: an `ites` binary to use instead of building one.
bin="${ITES_BIN:-}"
if [[ -z "$bin" ]]; then
  cargo build --release -q -p ites-cli
  bin=target/release/ites
fi
mkdir -p "$out"
jobs=()
for algo in ites hrac; do
  for seed in 1 2 3; do
    jobs+=("$algo $seed")
  done
done
run() {
  local algo=$1 seed=$2
  "$bin" train --env HazardReach --algo "$algo" --seed "$seed" --steps 40000 --eval-every 2500 \
    --quiet --out "$out/$algo-s$seed" "${extra[@]}" >"$out/$algo-s$seed.log" 2>&1
}
export -f run; export out bin
for j in "${jobs[@]}"; do
  run $j &
  while (( $(jobs -rp | wc -l) >= 2 )); do wait -n; done
done
wait
python3 - "$out" <<'PY'
import csv, sys, os
out = sys.argv[1]
rows, ok = [], True
for algo in ("ites", "hrac"):
    succ_all, cost_all = [], []
    for seed in (1, 2, 3):
        path = os.path.join(out, f"{algo}-s{seed}", "evaluations.csv")
        evs = [r for r in csv.DictReader(open(path)) if int(r["step"]) >= 24000]
        # Every evaluation has the same number of episodes: the episode-weighted mean is the mean.
        s = sum(float(r["success_rate"]) for r in evs) / len(evs)
        c = sum(float(r["mean_cost"]) for r in evs) / len(evs)
        worst = min(float(r["success_rate"]) for r in evs)
        succ_all.append(s); cost_all.append(c)
        print(f"{algo:5s} seed {seed}: success {s:.2f} (lowest evaluation {worst:.1f}), episode cost {c:.2f}, {len(evs)} evaluations")
        ok &= s >= 0.8
    m = lambda v: sum(v) / len(v)
    print(f"{algo:5s} mean:   success {m(succ_all):.2f}, episode cost {m(cost_all):.2f}")
    if algo == "ites":
        ok &= all(c <= 2.0 for c in cost_all)
    else:
        ok &= m(cost_all) > 2.0 * 1.5
print("check holds" if ok else "check FAILS")
PY

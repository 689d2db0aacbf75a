#!/usr/bin/env bash
# Long training runs that can span several sittings: every (algorithm, seed) run of a grid is
# one `ites train` with its own output directory, skipped once its summary reaches the budget, so
# the script can be stopped and started again and only unfinished runs are done: an
# interrupted run continues from its newest checkpoint (`ites train --resume`, bit for bit
# the uninterrupted run). At the end it prints a markdown table of the finished runs
# (final value = mean of the last two evaluations; mean ± std over seeds) and writes it, with
# every run's evaluations, to OUT/table.md and OUT/evaluations.csv, and draws their learning
# curves (`ites plot --each`: each algorithm's mean over seeds, every seed thin) to OUT/curves.png.
#
#   bash scripts/long-runs.sh OUT ENV STEPS "ALGOS" "SEEDS" [JOBS] [-- extra ites train args]
#   e.g. bash scripts/long-runs.sh runs/pg1-1e6 PointGoal1 1000000 "ites hrac hrac-lag td3-lag" "0 1 2 3 4" 2
#
# ITES_BIN: an `ites` binary to use instead of building one. ITES_THREADS: threads per run
# (`ites train --threads`; default the machine's cores): 1 when JOBS runs share the cores, so
# that no run's threads wait on each other across the others' time slices (same bits either way).
set -euo pipefail
cd "$(dirname "$0")/.."
out=$1 env=$2 steps=$3 algos=$4 seeds=$5 jobs=${6:-2}
shift $(( $# >= 6 ? 6 : $# ))
[[ "${1:-}" == "--" ]] && shift
extra=("$@")
bin="${ITES_BIN:-}"
threads=()
if [[ -n "${ITES_THREADS:-}" ]]; then threads=(--threads "$ITES_THREADS"); fi
if [[ -z "$bin" ]]; then
  cargo build --release -q -p ites-cli
  bin=target/release/ites
fi
mkdir -p "$out"
for algo in $algos; do
  for seed in $seeds; do
    dir="$out/$algo-s$seed"
    # `ites train` rewrites summary.json at every evaluation: a run is finished when its
    # summary reaches the budget.
    if [[ -f "$dir/summary.json" ]] && python3 -c 'import json, sys
sys.exit(0 if json.load(open(sys.argv[1]))["steps"] >= int(sys.argv[2]) else 1)' "$dir/summary.json" "$steps"; then
      continue
    fi
    if compgen -G "$dir/checkpoints/*.ckpt" >/dev/null; then
      "$bin" train --resume "$dir" --steps "$steps" --quiet "${threads[@]}" >>"$dir.log" 2>&1 &
    else
      rm -rf "$dir"
      "$bin" train --env "$env" --algo "$algo" --seed "$seed" --steps "$steps" --quiet --out "$dir" \
        "${threads[@]}" "${extra[@]}" >"$dir.log" 2>&1 &
    fi
    while (( $(jobs -rp | wc -l) >= jobs )); do wait -n || true; done
  done
done
wait || true
python3 - "$out" "$env" "$steps" "$algos" "$seeds" <<'PY'
import csv, json, math, os, sys
out, env, steps, algos, seeds = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4].split(), sys.argv[5].split()
rows, lines = [], []
for algo in algos:
    finals = []
    for seed in seeds:
        d = os.path.join(out, f"{algo}-s{seed}")
        p = os.path.join(d, "summary.json")
        if not os.path.exists(p) or json.load(open(p))["steps"] < steps:
            continue
        evs = list(csv.DictReader(open(os.path.join(d, "evaluations.csv"))))
        for e in evs:
            rows.append({"algo": algo, "seed": seed, **e})
        last = evs[-2:]
        f = {k: sum(float(e[k]) for e in last) / len(last)
             for k in ("success_rate", "goals_per_episode", "mean_reward", "mean_cost")}
        f["seconds"] = json.load(open(os.path.join(d, "summary.json")))["seconds"]
        finals.append(f)
    if not finals:
        continue
    def ms(k):
        v = [f[k] for f in finals]
        m = sum(v) / len(v)
        s = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
        return f"{m:.2f} ± {s:.2f}"
    per_seed = ", ".join(f"{f['mean_reward']:.2f}/{f['mean_cost']:.1f}" for f in finals)
    lines.append(f"| {algo} | {len(finals)} | {ms('success_rate')} | {ms('goals_per_episode')} | {ms('mean_reward')} | "
                 f"{ms('mean_cost')} | {per_seed} | {sum(f['seconds'] for f in finals) / len(finals):.0f} |")
table = (f"{env}, {steps} agent steps per run (final = mean of the last two evaluations; mean ± std over seeds)\n\n"
         "| algorithm | seeds | success | goals / episode | reward | episode cost | per seed (reward/cost) | s per run |\n"
         "|---|---:|---|---|---|---|---|---:|\n" + "\n".join(lines) + "\n")
print(table)
open(os.path.join(out, "table.md"), "w").write(table)
if rows:
    with open(os.path.join(out, "evaluations.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
PY
# The run directories, not OUT/evaluations.csv: their summaries carry the cost limit line.
runs=()
for algo in $algos; do
  for seed in $seeds; do
    if [[ -f "$out/$algo-s$seed/evaluations.csv" ]]; then runs+=("$out/$algo-s$seed"); fi
  done
done
if (( ${#runs[@]} > 0 )); then
  "$bin" plot --each --out "$out/curves.png" "${runs[@]}"
fi

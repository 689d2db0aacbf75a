#!/usr/bin/env bash
# Reads recordings of every kind with real readers (part of the README's test command):
# the official MCAP library for Python checks channels, schemas, counts and log times, and
# every JSON message is validated against the schema embedded in the file and against
# Foxglove's published JSON Schemas (@foxglove/schemas from npm). Installs both (pinned,
# tests/readers/) into target/readers on first use.
#
#   bash scripts/check-recordings.sh [ITES_BINARY] [EXTRA_RECORDING[=KIND] ...]
#
# Recordings checked: `ites train` runs of HazardReach (scene of every evaluation episode),
# PointGoal1 and SafeAntMazeC (hazards, walls), a resumed run, and any given (C and MuJoCo
# hosts' recordings: KIND host).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${1:-target/debug/ites}"
shift || true
root="$PWD/target/readers"
mkdir -p "$root"
if [[ ! -x "$root/venv/bin/python" ]] || ! "$root/venv/bin/python" -c 'import mcap, jsonschema' 2>/dev/null; then
  python3 -m venv "$root/venv"
  "$root/venv/bin/pip" install -q --disable-pip-version-check -r tests/readers/requirements.txt
fi
if [[ ! -d "$root/node/node_modules/@foxglove/schemas" ]]; then
  mkdir -p "$root/node"
  cp tests/readers/package.json "$root/node/"
  (cd "$root/node" && npm install --silent --no-audit --no-fund >/dev/null)
fi
(cd "$root/node" && NODE_PATH="$root/node/node_modules" node "$OLDPWD/tests/readers/export_schemas.js") >"$root/foxglove-schemas.json"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$bin" train --env HazardReach --steps 2000 --seed 1 --quiet --out "$work/hr" --record "$work/hr.mcap" \
  --record-scene eval >/dev/null
"$bin" train --env PointGoal1 --steps 1000 --seed 1 --quiet --out "$work/pg" --record "$work/pg.mcap" \
  --set schedule.eval_every_steps=500 --set schedule.eval_episodes=1 >/dev/null
"$bin" train --env SafeAntMazeC --steps 600 --seed 1 --quiet --out "$work/am" --record "$work/am.mcap" \
  --set schedule.eval_every_steps=300 --set schedule.eval_episodes=1 >/dev/null
"$bin" train --env HazardReach --steps 800 --seed 3 --quiet --out "$work/rs" >/dev/null
"$bin" train --resume "$work/rs" --steps 1600 --quiet --record "$work/rs.mcap" >/dev/null
"$root/venv/bin/python" tests/readers/check_recordings.py "$root/foxglove-schemas.json" \
  "$work/hr.mcap=scene" "$work/pg.mcap=scene" "$work/am.mcap=scene" "$work/rs.mcap=resumed" "$@"

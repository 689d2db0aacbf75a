#!/usr/bin/env bash
# The whole test suite (the README's test command):
# 1. MuJoCo 2.2.2 is fetched from PyPI for the MuJoCo host test (in CI a failed fetch fails
#    the run; elsewhere that one test says it was skipped);
# 2. every crate's tests in the dev profile (our code at opt-level 2 with debug assertions,
#    dependencies fully optimised): unit, property, gradient, learning, C/C++/MuJoCo hosts;
# 3. recordings read by real readers (scripts/check-recordings.sh);
# 4. the Python package's tests (scripts/python-test.sh);
# 5. every frozen-digest test again in an optimised build (profile `golden`), where it must
#    reproduce the same bits as in the dev build.
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ -z "${ITES_MUJOCO_DIR:-}" ]]; then
  if dir="$(bash scripts/fetch-mujoco.sh "$PWD/target/mujoco-2.2.2")"; then
    export ITES_MUJOCO_DIR="$dir"
  elif [[ "${CI:-}" == "true" ]]; then
    echo "MuJoCo 2.2.2 could not be fetched; CI needs it" >&2
    exit 1
  else
    echo "note: MuJoCo 2.2.2 could not be fetched; the MuJoCo host test will be skipped" >&2
  fi
fi
# The C, C++ and MuJoCo hosts' tests keep their recordings here for the readers below.
export ITES_KEEP_RECORDINGS="$PWD/target/host-recordings"
rm -rf "$ITES_KEEP_RECORDINGS"
cargo test --workspace --all-targets
# Recordings of every kind read by the official MCAP reader for Python, their JSON messages
# validated against Foxglove's published schemas (installs both from PyPI and npm).
shopt -s nullglob
hosts=("$ITES_KEEP_RECORDINGS"/*.mcap)
if [[ "${CI:-}" == "true" && ${#hosts[@]} -lt 4 ]]; then
  echo "the C, C++ and MuJoCo host tests left ${#hosts[@]} recordings; expected 4" >&2
  exit 1
fi
bash scripts/check-recordings.sh target/debug/ites "${hosts[@]/%/=host}"
# The Python package: its wheel built and installed into a venv, pytest (the Ray sweep test
# included), ites.train compared with the `ites` binary built above.
ITES_PY_RAY=1 ITES_CLI="$PWD/target/debug/ites" bash scripts/python-test.sh
cargo test --profile golden -p ites-kernel --all-targets -- golden determinis frozen

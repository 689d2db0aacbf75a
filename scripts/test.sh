#!/usr/bin/env bash
# The whole test suite: every crate's tests in the dev profile (optimised dependencies,
# debug assertions on), then the determinism tests once more in release, where they must
# reproduce the same frozen digests.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
cargo test --release -p ites-kernel --test determinism

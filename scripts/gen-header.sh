#!/usr/bin/env bash
# Regenerates include/ites.h from ffi/src with the pinned cbindgen (CI checks it: .ci/run).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
want="$(cat "$root/ffi/cbindgen.version")"
have="$(cbindgen --version 2>/dev/null | awk '{print $2}' || true)"
if [[ "$have" != "$want" ]]; then
  echo "gen-header: cbindgen $want is required (found '${have:-none}'):" >&2
  echo "  cargo install cbindgen --version $want --locked" >&2
  exit 1
fi
cd "$root"
cbindgen --quiet --config ffi/cbindgen.toml --crate ites-ffi --output include/ites.h ffi

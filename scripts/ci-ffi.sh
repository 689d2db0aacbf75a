#!/usr/bin/env bash
# The libites part of CI (called by .ci/run; safe to run by hand):
# 1. the pinned cbindgen regenerates include/ites.h, and any drift from the committed header
#    fails the run;
# 2. MuJoCo 2.2.2 is fetched from PyPI into target/mujoco-2.2.2 (the MuJoCo host test must
#    not be skipped in CI);
# 3. the ffi crate's tests: unit tests of the ABI, the C/C++ programs of tests/ with
#    sanitizers (static and dynamic), the MuJoCo host; clippy and rustfmt on ffi/;
# 4. scripts/install-c.sh into a scratch prefix, then a C program built only with
#    `pkg-config ites` (static and shared) must train.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
export CI="${CI:-true}"

want="$(cat ffi/cbindgen.version)"
if [[ "$(cbindgen --version 2>/dev/null | awk '{print $2}' || true)" != "$want" ]]; then
  echo "== installing cbindgen $want"
  cargo install cbindgen --version "$want" --locked
fi
echo "== include/ites.h is generated from ffi/src (cbindgen $want)"
bash scripts/gen-header.sh
git diff --exit-code include/ites.h || {
  echo "include/ites.h is out of date: run bash scripts/gen-header.sh and commit it" >&2
  exit 1
}

echo "== MuJoCo 2.2.2"
ITES_MUJOCO_DIR="$(bash scripts/fetch-mujoco.sh "$root/target/mujoco-2.2.2")"
export ITES_MUJOCO_DIR

echo "== ffi tests"
cargo test -p ites-ffi
cargo clippy -p ites-ffi --no-deps --all-targets -- -D warnings
rustfmt --edition 2024 --check ffi/src/*.rs ffi/tests/*.rs ffi/tests/common/*.rs

echo "== install and link through pkg-config"
prefix="$(mktemp -d)"
trap 'rm -rf "$prefix"' EXIT
bash scripts/install-c.sh "$prefix/usr"
export PKG_CONFIG_PATH="$prefix/usr/lib/pkgconfig"
cc -std=c11 -Wall -Wextra -Werror -pedantic -O1 $(pkg-config --cflags ites) tests/ffi_train.c \
  $(pkg-config --libs ites) -Wl,-rpath,"$prefix/usr/lib" -o "$prefix/train-shared"
cc -std=c11 -Wall -Wextra -Werror -pedantic -O1 $(pkg-config --cflags ites) tests/ffi_train.c \
  "$prefix/usr/lib/libites.a" $(pkg-config --libs-only-other --static ites) -lm -lpthread -ldl \
  -o "$prefix/train-static"
"$prefix/train-shared" | tail -n 1
"$prefix/train-static" | tail -n 1
echo "ffi: all checks passed"

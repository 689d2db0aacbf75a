#!/usr/bin/env bash
# Installs libites for C and C++ users without cargo-c:
#   bash scripts/install-c.sh PREFIX
# builds the release libraries and writes
#   PREFIX/include/ites.h, PREFIX/include/ites.hpp,
#   PREFIX/lib/libites.a, PREFIX/lib/libites.so, PREFIX/lib/pkgconfig/ites.pc
# (with cargo-c the same is `cargo cinstall --release -p ites-ffi --prefix=PREFIX`).
set -euo pipefail
if [[ $# -ne 1 ]]; then
  echo "usage: $0 PREFIX" >&2
  exit 2
fi
root="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$1"
prefix="$(cd "$1" && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
version="$(sed -n 's/^version = "\(.*\)"/\1/p' "$root/Cargo.toml" | head -n 1)"
(cd "$root" && cargo build --release -p ites-ffi --lib)
install -d "$prefix/include" "$prefix/lib/pkgconfig"
install -m 644 "$root/include/ites.h" "$root/include/ites.hpp" "$prefix/include/"
install -m 644 "$target/release/libites.a" "$prefix/lib/"
install -m 755 "$target/release/libites.so" "$prefix/lib/"
cat > "$prefix/lib/pkgconfig/ites.pc" <<PC
prefix=$prefix
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: ites
Description: ITES safe hierarchical RL agent and built-in simulations (C ABI)
Version: $version
Libs: -L\${libdir} -lites
Libs.private: -lm -lpthread -ldl
Cflags: -I\${includedir}
PC
echo "installed libites $version into $prefix"

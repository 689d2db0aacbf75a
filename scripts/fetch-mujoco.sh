#!/usr/bin/env bash
# Fetches MuJoCo 2.2.2 (library + C headers) from its PyPI wheel and unpacks it into a cache:
#   bash scripts/fetch-mujoco.sh [DIR]      (default: target/mujoco-2.2.2)
# Afterwards DIR/libmujoco.so.2.2.2 and DIR/include/mujoco/mujoco.h exist. Idempotent.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
dir="${1:-$root/target/mujoco-2.2.2}"
if [[ -f "$dir/libmujoco.so.2.2.2" && -f "$dir/include/mujoco/mujoco.h" ]]; then
  echo "$dir"
  exit 0
fi
mkdir -p "$dir/wheel"
python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
  --python-version 3.10 --platform manylinux2014_x86_64 mujoco==2.2.2 -d "$dir/wheel" >&2
wheel="$(ls "$dir"/wheel/mujoco-2.2.2-*.whl | head -n 1)"
python3 - "$wheel" "$dir" <<'PY'
import os, sys, zipfile
wheel, out = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(wheel) as z:
    for n in z.namelist():
        if n == "mujoco/libmujoco.so.2.2.2":
            dest = os.path.join(out, "libmujoco.so.2.2.2")
        elif n.startswith("mujoco/include/mujoco/") and n.endswith(".h"):
            dest = os.path.join(out, "include", "mujoco", os.path.basename(n))
        else:
            continue
        os.makedirs(os.path.dirname(dest), exist_ok=True)
        with z.open(n) as src, open(dest, "wb") as dst:
            dst.write(src.read())
PY
test -f "$dir/libmujoco.so.2.2.2" && test -f "$dir/include/mujoco/mujoco.h"
echo "$dir"

#!/usr/bin/env bash
# The Python package's tests, from a fresh machine (only PyPI and crates.io needed):
# 1. a venv under target/ (target/py-venv) with the pinned maturin, numpy, gymnasium and
#    pytest of python/requirements-test.txt (and, with ITES_PY_RAY=1, Ray from
#    python/requirements-ray.txt, for the Ray sweep test);
# 2. the abi3 wheel built from python/ by that maturin (release profile of python/Cargo.toml,
#    its own Cargo.lock, --locked; cargo's output in $CARGO_TARGET_DIR/py, default target/py)
#    and installed into the venv;
# 3. pytest on python/tests.
# The test comparing `ites.train` with `ites train` file by file runs when an `ites` binary
# of the same sources is at hand: $ITES_CLI, or target/debug/ites brought up to date with
# `cargo build -p ites-cli` when it exists (ITES_PY_CLI=1 builds it when it does not;
# ITES_PY_CLI=0 never uses it). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
started=$SECONDS
stamp() { echo "== python-test [$((SECONDS - started)) s] $*"; }

python="${PYTHON:-python3}"
"$python" -c 'import sys; assert sys.version_info >= (3, 10), "Python 3.10 or newer is needed"'

root_target="${CARGO_TARGET_DIR:-$root/target}"
venv="$root/target/py-venv"
py_target="${ITES_PY_TARGET_DIR:-$root_target/py}"

stamp "venv $venv"
if [[ ! -x "$venv/bin/python" ]]; then
  "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check -q)
"${pip[@]}" install -r python/requirements-test.txt
if [[ "${ITES_PY_RAY:-0}" == "1" ]]; then
  "${pip[@]}" install -r python/requirements-ray.txt
fi

stamp "wheel (maturin, release, cargo target $py_target)"
wheels="$py_target/wheels"
rm -f "$wheels"/ites-*.whl
CARGO_TARGET_DIR="$py_target" "$venv/bin/maturin" build --release --locked \
  -m python/Cargo.toml -i "$venv/bin/python" -o "$wheels"
wheel="$(ls -t "$wheels"/ites-*.whl | head -n 1)"
"${pip[@]}" install --force-reinstall --no-deps "$wheel"

if [[ -z "${ITES_CLI:-}" && "${ITES_PY_CLI:-}" != "0" ]]; then
  cli="$root_target/debug/ites"
  if [[ -x "$cli" || "${ITES_PY_CLI:-}" == "1" ]]; then
    stamp "the ites CLI (dev profile), for the CLI comparison"
    cargo build -q --locked -p ites-cli
    export ITES_CLI="$cli"
  fi
fi

stamp "pytest"
cd python
PYTHONDONTWRITEBYTECODE=1 "$venv/bin/pytest" -p no:cacheprovider -q tests "$@"
stamp "done"

#!/usr/bin/env bash
# The Python package's tests: builds the wheel (dev profile, sharing
# cargo's target/ with the Rust tests), installs it into a fresh virtual
# environment with numpy and pytest, and runs python/tests against the
# `avoid` binary of the same tree. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

venv="${AVOID_PY_VENV:-target/python-venv}"
rm -rf "$venv" target/wheels-test
python3 -m venv "$venv"
venv="$(cd "$venv" && pwd)"
"$venv/bin/pip" install --quiet --disable-pip-version-check "maturin>=1.8,<2" numpy pytest
cargo build --quiet --workspace --bins
"$venv/bin/maturin" build --quiet --profile dev --out target/wheels-test
"$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps target/wheels-test/*.whl
export AVOID_BIN="$PWD/target/debug/avoid"
cd python/tests   # not the source tree: the tests import the installed wheel
exec "$venv/bin/python" -m pytest -q "$@"

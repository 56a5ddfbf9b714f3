#!/usr/bin/env bash
# The test suite on a fresh machine: installs the software Vulkan driver
# (lavapipe) when it is missing — the WGSL kernel tests run every kernel on it
# and on the host device — then runs cargo test over the workspace, then the
# Python package's tests (python/test.sh). Extra arguments go to cargo.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! bash .ci/install-vulkan.sh; then
  echo "could not install lavapipe; the WGSL kernel tests need a Vulkan adapter" >&2
  exit 1
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
# --workspace: the Python package's native module is a workspace member, and
# building both in one feature resolution lets its build reuse every crate
# compiled here.
cargo test --workspace "$@"
# The Python package (pyo3 wheel + pytest); AVOID_SKIP_PYTHON=1 skips it.
if [ "${AVOID_SKIP_PYTHON:-0}" != 1 ]; then
  bash python/test.sh
fi

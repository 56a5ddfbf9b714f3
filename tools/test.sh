#!/usr/bin/env bash
# The test suite on a fresh machine: installs the software Vulkan driver
# (lavapipe) when it is missing — the WGSL kernel tests run every kernel on it
# and on the host device — then runs cargo test. Extra arguments go to cargo.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! bash .ci/install-vulkan.sh; then
  echo "could not install lavapipe; the WGSL kernel tests need a Vulkan adapter" >&2
  exit 1
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
exec cargo test "$@"

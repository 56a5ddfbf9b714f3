#!/usr/bin/env bash
# On a development machine: everything the device check needs on a GPU machine
# that has no Rust toolchain and no network, in one git-ignored folder:
#   device-bundle/avoid        the release binary (robot assets, the default model
#                              and the small parity fixtures are embedded)
#   device-bundle/debs/        the Vulkan loader packages (apt-get download), for
#                              machines without libvulkan1
# Then, in one call there: bash benches/device-check.sh (carry device-bundle),
# or bash benches/device-train.sh (carry device-bundle and assets/weights/data).
set -euo pipefail
cd "$(dirname "$0")/.."
bundle=device-bundle
rm -rf "$bundle"
mkdir -p "$bundle/debs"
cargo build --release --quiet
cp target/release/avoid "$bundle/avoid"
strip "$bundle/avoid" 2>/dev/null || true
( cd "$bundle/debs" && apt-get download libvulkan1 2>/dev/null ) || echo "note: could not download libvulkan1 (the check then needs the machine's own loader)"
du -sh "$bundle"
echo "total bytes: $(du -sb "$bundle" | cut -f1) (must stay well under 64 MiB)"

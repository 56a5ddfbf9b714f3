#!/usr/bin/env bash
# Installs the software Vulkan driver (Mesa lavapipe) that the tests run on.
# Mesa 25 from bookworm-backports runs compute 5-7x faster than bookworm's 22.3
# (shared/reference/wgpu-notes.md §1). The archive address is taken from the
# machine's own apt sources so no registry host is written into the repository.
set -euo pipefail

if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi

installed=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
if [ -n "$installed" ] && [ "${installed%%.*}" -ge 25 ] 2>/dev/null && ldconfig -p | grep libvulkan.so.1 >/dev/null; then
  echo "lavapipe already installed: mesa-vulkan-drivers $installed"
  exit 0
fi

uri=""
if [ -f /etc/apt/sources.list.d/debian.sources ]; then
  uri=$(sed -n 's/^URIs: *//p' /etc/apt/sources.list.d/debian.sources | grep -v security | head -n1)
fi
if [ -z "$uri" ] && [ -f /etc/apt/sources.list ]; then
  uri=$(awk '$1=="deb" && $0 !~ /security/ {print $2; exit}' /etc/apt/sources.list)
fi
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")

export DEBIAN_FRONTEND=noninteractive
if [ -n "$uri" ] && [ "$codename" = "bookworm" ]; then
  echo "deb $uri bookworm-backports main" | $SUDO tee /etc/apt/sources.list.d/bookworm-backports.list >/dev/null
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends -t bookworm-backports mesa-vulkan-drivers libvulkan1
else
  echo "no bookworm Debian source found (uri='$uri', codename='$codename'); installing the distribution's Mesa"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1
fi
ls /usr/share/vulkan/icd.d/

#!/usr/bin/env bash
# System libraries that the Python wheels need on a fresh Debian machine:
# libusb for `import open3d`, Vulkan/Mesa for Open3D's offscreen renderer, Chromium for
# the test that opens report.html in a real browser (headless).
set -euo pipefail
need=()
for pkg in libusb-1.0-0 libvulkan1 mesa-vulkan-drivers libegl1 libgl1 chromium; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

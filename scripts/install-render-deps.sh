#!/usr/bin/env bash
# Installs what `capture render` (and the pictures of `capture report`) need at run time:
# Mesa's EGL and its software OpenGL driver (llvmpipe), so MuJoCo renders headless on the CPU
# without a display or a GPU. Nothing else in the project needs these: builds and tests run
# without them, and `capture render` says when they are missing.
#
# Debian and Ubuntu (apt). Run as root, or it uses sudo.
set -euo pipefail
packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libgl1)
if ! command -v apt-get >/dev/null; then
    echo "install-render-deps: no apt-get here; install Mesa's EGL (libEGL.so.1 with the" >&2
    echo "llvmpipe/swrast driver) with this system's package manager" >&2
    exit 1
fi
sudo=()
if [ "$(id -u)" -ne 0 ]; then
    sudo=(sudo)
fi
"${sudo[@]}" apt-get update
DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y --no-install-recommends "${packages[@]}"
echo "install-render-deps: installed ${packages[*]}"

#!/usr/bin/env bash
# A minimal Debian bookworm root file system from Debian's package archive, for the local
# stand-ins of the images deploy/Dockerfile names (base-image.sh, rust-image.sh): debootstrap
# (installed if missing) with --variant=minbase, then without the package lists and caches
# an image needs no copy of.
#
#   deploy/ci/debootstrap.sh ROOTFS [PACKAGES]   # PACKAGES comma-separated; needs root
set -euo pipefail
rootfs=${1:?usage: debootstrap.sh ROOTFS [PACKAGES]}
packages=${2:-}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}

if ! command -v debootstrap >/dev/null; then
  echo "debootstrap: installing it"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
fi
echo "debootstrap: --variant=minbase${packages:+ --include=$packages} bookworm from $mirror"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
debootstrap --variant=minbase ${packages:+--include="$packages"} bookworm "$rootfs" "$mirror" \
  >"$log" 2>&1 || {
  tail -20 "$log" >&2
  exit 1
}
rm -rf "$rootfs/var/lib/apt/lists/"* "$rootfs/var/cache/apt/"*.bin \
  "$rootfs/var/cache/apt/archives/"*.deb

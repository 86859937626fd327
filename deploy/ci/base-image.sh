#!/usr/bin/env bash
# Makes the base image deploy/Dockerfile names (`debian:bookworm-slim`) on a Docker engine that
# cannot pull: a minimal Debian bookworm from Debian's package archive by debootstrap,
# imported with `docker import`. An image already present under that tag is reused.
#
#   deploy/ci/base-image.sh            # needs root (debootstrap); installs debootstrap if missing
set -euo pipefail

TAG=debian:bookworm-slim
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}

if docker image inspect "$TAG" >/dev/null 2>&1; then
  echo "base image: $TAG is present, reused"
  exit 0
fi
if ! command -v debootstrap >/dev/null; then
  echo "base image: installing debootstrap"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
fi
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
echo "base image: debootstrap --variant=minbase bookworm from $MIRROR"
debootstrap --variant=minbase bookworm "$root/rootfs" "$MIRROR" >"$root/debootstrap.log" 2>&1 || {
  tail -20 "$root/debootstrap.log" >&2
  exit 1
}
# What an image needs no copy of: package lists and caches.
rm -rf "$root/rootfs/var/lib/apt/lists/"* "$root/rootfs/var/cache/apt/"*.bin \
  "$root/rootfs/var/cache/apt/archives/"*.deb
tar -C "$root/rootfs" -c . | docker import \
  --change 'CMD ["bash"]' \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  - "$TAG" >/dev/null
echo "base image: $TAG imported ($(docker image inspect --format '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}'))"

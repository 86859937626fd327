#!/usr/bin/env bash
# Makes the base image deploy/Dockerfile names (`debian:bookworm-slim`) on a Docker engine that
# cannot pull: a minimal Debian bookworm from Debian's package archive by debootstrap,
# imported with `docker import`. An image already present under that tag is reused.
#
#   deploy/ci/base-image.sh            # needs root (debootstrap); installs debootstrap if missing
set -euo pipefail

TAG=debian:bookworm-slim

if docker image inspect "$TAG" >/dev/null 2>&1; then
  echo "base image: $TAG is present, reused"
  exit 0
fi
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
"$(dirname "${BASH_SOURCE[0]}")/debootstrap.sh" "$root/rootfs"
tar -C "$root/rootfs" -c . | docker import \
  --change 'CMD ["bash"]' \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  - "$TAG" >/dev/null
echo "base image: $TAG imported ($(docker image inspect --format '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}'))"

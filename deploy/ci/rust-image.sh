#!/usr/bin/env bash
# Makes the builder base deploy/Dockerfile names (`rust:1.95-bookworm`) on a Docker engine that
# cannot pull: Debian bookworm by debootstrap, with the packages the official image's builder
# needs here (gcc, g++ for nvcc in deploy/Dockerfile.cuda, libc6-dev, make, binutils for
# objcopy, and the python3 and curl the Dockerfile would otherwise install), plus this host's
# Rust 1.95 toolchain (rustc, cargo, the standard library; no docs) under /usr/local/rust, laid
# out as the official image's environment is (CARGO_HOME=/usr/local/cargo, cargo and rustc on
# PATH). An image already present under that tag is reused if it has g++ (earlier stand-ins
# lacked it), else made again.
#
#   deploy/ci/rust-image.sh        # needs root (debootstrap) and a rustup toolchain 1.95
set -euo pipefail

RUST_VERSION=1.95
TAG=rust:$RUST_VERSION-bookworm
PACKAGES=ca-certificates,curl,python3,gcc,g++,libc6-dev,make,binutils,pkg-config

if docker image inspect "$TAG" >/dev/null 2>&1; then
  if docker run --rm --network=none --entrypoint sh "$TAG" -c 'command -v g++' >/dev/null 2>&1; then
    echo "rust image: $TAG is present, reused"
    exit 0
  fi
  echo "rust image: $TAG lacks g++; made again"
  docker image rm "$TAG" >/dev/null
fi
# The active toolchain where it is 1.95, else rustup's 1.95.x.
toolchain=""
if rustc -V 2>/dev/null | grep -q "^rustc $RUST_VERSION\."; then
  toolchain=$(rustc --print sysroot)
else
  for name in "$RUST_VERSION" "$RUST_VERSION.0"; do
    found=$(rustup which --toolchain "$name" rustc 2>/dev/null) && toolchain=${found%/bin/rustc} && break
  done
fi
toolchain=$(readlink -f "${toolchain:-/nonexistent}")
[[ -x "$toolchain/bin/rustc" && -x "$toolchain/bin/cargo" ]] || {
  echo "rust image: no rustup toolchain $RUST_VERSION on this host (rustup toolchain install $RUST_VERSION)" >&2
  exit 1
}
"$toolchain/bin/rustc" -V | grep -q "^rustc $RUST_VERSION\." || {
  echo "rust image: $toolchain is not Rust $RUST_VERSION" >&2
  exit 1
}
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
"$(dirname "${BASH_SOURCE[0]}")/debootstrap.sh" "$root/rootfs" "$PACKAGES"
echo "rust image: Rust from $toolchain ($("$toolchain/bin/rustc" -V))"
mkdir -p "$root/rootfs/usr/local/rust" "$root/rootfs/usr/local/cargo/bin"
cp -a "$toolchain/bin" "$toolchain/lib" "$root/rootfs/usr/local/rust/"
for tool in cargo rustc rustdoc; do
  ln -s "/usr/local/rust/bin/$tool" "$root/rootfs/usr/local/cargo/bin/$tool"
done
tar -C "$root/rootfs" -c . | docker import \
  --change 'CMD ["bash"]' \
  --change 'ENV CARGO_HOME=/usr/local/cargo' \
  --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change "ENV RUST_VERSION=$RUST_VERSION" \
  - "$TAG" >/dev/null
echo "rust image: $TAG imported ($(docker image inspect --format '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}'))"

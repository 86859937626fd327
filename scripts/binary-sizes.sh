#!/usr/bin/env bash
# The sizes the README's "The image" paragraph quotes: the release binary as cargo writes it,
# the same binary stripped of its debug information as deploy/Dockerfile's build stage strips
# it (`objcopy --strip-debug`, symbols kept), and libmujoco, the two files the runtime image
# adds to its base (with a user, a few KB). It builds nothing.
#
#   scripts/binary-sizes.sh [BINARY]   # default target/release/capture
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
binary=${1:-$repo/target/release/capture}
lib=$repo/third_party/mujoco/lib/libmujoco.so.3.17.0
[[ -f "$binary" ]] || { echo "binary-sizes: $binary is missing (cargo build --release -p capture)" >&2; exit 1; }
[[ -f "$lib" ]] || { echo "binary-sizes: $lib is missing (scripts/fetch-mujoco.sh)" >&2; exit 1; }
stripped=$(mktemp)
trap 'rm -f "$stripped"' EXIT
objcopy --strip-debug "$binary" "$stripped"
mb() { awk -v bytes="$1" 'BEGIN { printf "%.1f MB", bytes / 1e6 }'; }
full=$(stat -c %s "$binary")
small=$(stat -c %s "$stripped")
mujoco=$(stat -c %s "$lib")
echo "date:        $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "machine:     $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores"
echo "binary:      $full bytes ($(mb "$full")), $binary"
echo "stripped:    $small bytes ($(mb "$small")), objcopy --strip-debug as in deploy/Dockerfile"
echo "libmujoco:   $mujoco bytes ($(mb "$mujoco"))"
echo "image adds:  $(mb $((small + mujoco))) over its base (stripped binary + libmujoco)"

#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0 from PyPI's `mujoco==3.17.0` wheel, checks its sha256, and keeps
# `libmujoco.so.3.17.0` and the C headers in `third_party/mujoco/` (ignored by git).
#
#   scripts/fetch-mujoco.sh           # idempotent: does nothing when a verified copy is there
#   scripts/fetch-mujoco.sh --force   # fetch again, for example after a corrupt copy
#
# The wheel is chosen by its exact name, not by this machine's Python: the shared library
# inside is the same for every CPython tag, so one pinned file and one pinned hash suffice.
set -euo pipefail

MUJOCO_VERSION=3.17.0
WHEEL=mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
WHEEL_URL=https://files.pythonhosted.org/packages/90/b8/1d1ccbee32bf9ffc26fe2f62207c4bae173c8791ee0da437c821c12a5c26/$WHEEL
WHEEL_SHA256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
dest="$root/third_party/mujoco"
stamp="$dest/VERIFIED"

if [[ "${1:-}" != "--force" && -f "$stamp" && -f "$dest/lib/libmujoco.so.$MUJOCO_VERSION" ]]; then
  exit 0
fi
if [[ "$(uname -m)" != "x86_64" || "$(uname -s)" != "Linux" ]]; then
  echo "capture: MuJoCo is fetched for Linux x86_64 only; this is $(uname -s) $(uname -m)." >&2
  exit 1
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The wheel is kept in third_party/wheels/: a later --force, or a Docker build whose context
# carries it (deploy/ci/source-image.sh), reuses it once its hash checks out.
wheels="$root/third_party/wheels"
mkdir -p "$wheels"
if [[ -f "$wheels/$WHEEL" ]] && [[ "$(sha256sum "$wheels/$WHEEL" | cut -d' ' -f1)" == "$WHEEL_SHA256" ]]; then
  echo "capture: MuJoCo $MUJOCO_VERSION from the verified wheel in $wheels" >&2
  cp "$wheels/$WHEEL" "$work/$WHEEL"
else
  echo "capture: fetching MuJoCo $MUJOCO_VERSION from PyPI ($WHEEL)" >&2
  if ! curl -fsSL --retry 3 -o "$work/$WHEEL" "$WHEEL_URL"; then
    echo "capture: direct download failed, trying pip download" >&2
    python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
      --platform manylinux_2_28_x86_64 --implementation cp -d "$work" "mujoco==$MUJOCO_VERSION"
  fi
fi
got=$(sha256sum "$work/$WHEEL" | cut -d' ' -f1)
if [[ "$got" != "$WHEEL_SHA256" ]]; then
  echo "capture: sha256 mismatch for $WHEEL: expected $WHEEL_SHA256, got $got" >&2
  exit 1
fi
cp "$work/$WHEEL" "$wheels/$WHEEL.tmp" && mv "$wheels/$WHEEL.tmp" "$wheels/$WHEEL"

python3 - "$work/$WHEEL" "$work/x" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    for name in z.namelist():
        if name == f"mujoco/libmujoco.so.3.17.0" or name.startswith("mujoco/include/"):
            z.extract(name, sys.argv[2])
PY

rm -rf "$dest.tmp"
mkdir -p "$dest.tmp/lib"
mv "$work/x/mujoco/include" "$dest.tmp/include"
mv "$work/x/mujoco/libmujoco.so.$MUJOCO_VERSION" "$dest.tmp/lib/"
ln -s "libmujoco.so.$MUJOCO_VERSION" "$dest.tmp/lib/libmujoco.so"
(cd "$dest.tmp/lib" && sha256sum "libmujoco.so.$MUJOCO_VERSION") > "$dest.tmp/VERIFIED"
rm -rf "$dest"
mv "$dest.tmp" "$dest"
echo "capture: MuJoCo $MUJOCO_VERSION is in $dest" >&2

#!/usr/bin/env bash
# Assembles a CUDA 13.0 toolkit tree from PyPI's wheels, pinned by sha256, for building the
# `cuda` feature (candle-kernels' nvcc build, cudarc linked dynamically) with no CUDA install
# and no GPU. scripts/check-cuda-build.sh and deploy/Dockerfile.cuda both use it.
#
#   scripts/fetch-cuda.sh [--wheels DIR] [--into DIR] [--vendor DIR] [--cudarc-src DIR] [--force]
#
#   --wheels DIR      where the wheels are kept: a wheel already there is used once its hash
#                     checks out, and only missing ones are downloaded (pip) (default
#                     third_party/cuda/wheels)
#   --into DIR        where the tree is unpacked; the toolkit is DIR/nvidia/cu13, the CUDA_HOME
#                     to build with (default third_party/cuda/root)
#   --vendor DIR      crates vendored by `cargo vendor --versioned-dirs`, searched for cudarc
#                     before the cargo registry (default vendor/)
#   --cudarc-src DIR  cudarc's crate source, whose driver bindings list the symbols of the
#                     driver stub (default: found in --vendor or the cargo registry, at the
#                     version Cargo.lock pins; run `cargo fetch --locked` first)
#   --force           unpack again even where the tree's stamp says it is complete
#
# The wheels unpack into one toolkit tree with nvcc, the headers, cudart, cuBLAS, cuRAND and
# NVRTC. The driver library libcuda.so is not on PyPI: the script writes a link-time stub of it
# (lib/stubs/libcuda.so, soname libcuda.so.1) exporting every cu* symbol of cudarc's driver
# bindings, each returning CUDA_ERROR_UNKNOWN. Nothing bakes a path to the stub into a binary,
# so on a GPU machine the binary loads the real driver's libcuda.so.1.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
wheels_dir="$root/third_party/cuda/wheels"
tree_dir="$root/third_party/cuda/root"
vendor_dir="$root/vendor"
cudarc_src=""
force=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --wheels) wheels_dir=$2; shift 2 ;;
    --into) tree_dir=$2; shift 2 ;;
    --vendor) vendor_dir=$2; shift 2 ;;
    --cudarc-src) cudarc_src=$2; shift 2 ;;
    --force) force=1; shift ;;
    *) echo "usage: $0 [--wheels DIR] [--into DIR] [--vendor DIR] [--cudarc-src DIR] [--force]" >&2; exit 2 ;;
  esac
done
cuda_home="$tree_dir/nvidia/cu13"

# The wheels of CUDA 13.0 that the cuda-toolkit==13.0.2 meta-package pins: file, sha256.
wheels=$(cat <<'EOF'
nvidia_cuda_nvcc-13.0.88-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl 56fe502eb77625a12f25172caa3cdddb4e4c8ba2c8c17dba44b164761b380f03
nvidia_cuda_crt-13.0.88-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl 2c8043c7c9e02492716426e9919fc78d2c5b3b2a7a768a88e952676b08aa55a4
nvidia_nvvm-13.0.88-py3-none-manylinux2010_x86_64.manylinux_2_12_x86_64.whl c5f41ffeb6466944a026dfa5317d7d85355c119bbec279205d22f1869d1054e0
nvidia_cuda_runtime-13.0.96-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl 7f82250d7782aa23b6cfe765ecc7db554bd3c2870c43f3d1821f1d18aebf0548
nvidia_cuda_cccl-13.0.85-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl e0da7ad981f3a8aff08241b5bfc1af868742a63e2762f53a5171c492ef242649
nvidia_cuda_nvrtc-13.0.88-py3-none-manylinux2010_x86_64.manylinux_2_12_x86_64.whl ad9b6d2ead2435f11cbb6868809d2adeeee302e9bb94bcf0539c7a40d80e8575
nvidia_curand-10.4.0.35-py3-none-manylinux_2_27_x86_64.whl 1aee33a5da6e1db083fe2b90082def8915f30f3248d5896bcec36a579d941bfc
nvidia_cublas-13.1.0.3-py3-none-manylinux_2_27_x86_64.whl ee8722c1f0145ab246bccb9e452153b5e0515fd094c3678df50b2a0888b8b171
EOF
)

say() { echo "fetch-cuda: $*" >&2; }
verified() { [[ -f "$1" && "$(sha256sum "$1" | cut -d' ' -f1)" == "$2" ]]; }

# 1. The wheels: those missing (or corrupt) are downloaded by name and version, with pip
#    checking the pinned hash.
mkdir -p "$wheels_dir"
requirements=""
while read -r file sha; do
  verified "$wheels_dir/$file" "$sha" && continue
  name=${file%%-*}; rest=${file#*-}; version=${rest%%-*}
  requirements+="${name//_/-}==$version --hash=sha256:$sha"$'\n'
done <<<"$wheels"
if [[ -n "$requirements" ]]; then
  say "downloading $(grep -c . <<<"$requirements") wheel(s) from PyPI into $wheels_dir"
  python3 -m pip --version >/dev/null 2>&1 || {
    say "pip is needed to download the CUDA wheels (python3 -m pip); or put them in $wheels_dir"
    exit 1
  }
  req_file=$(mktemp)
  trap 'rm -f "$req_file"' EXIT
  printf '%s' "$requirements" >"$req_file"
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
    --require-hashes -r "$req_file" -d "$wheels_dir"
fi
while read -r file sha; do
  verified "$wheels_dir/$file" "$sha" || { say "$file: missing or its sha256 is not $sha"; exit 1; }
done <<<"$wheels"

# 2. cudarc's driver bindings, for the stub's symbol list.
if [[ -z "$cudarc_src" ]]; then
  cudarc_version=$(awk '/^name = "cudarc"$/ { getline; gsub(/"/, "", $3); print $3; exit }' "$root/Cargo.lock")
  [[ -n "$cudarc_version" ]] || { say "cudarc is not in Cargo.lock"; exit 1; }
  for candidate in "$vendor_dir/cudarc-$cudarc_version" \
    "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/"cudarc-$cudarc_version"; do
    [[ -f "$candidate/src/driver/sys/mod.rs" ]] && cudarc_src=$candidate && break
  done
  [[ -n "$cudarc_src" ]] || { say "cudarc $cudarc_version's source not found (cargo fetch --locked)"; exit 1; }
fi
bindings="$cudarc_src/src/driver/sys/mod.rs"
[[ -f "$bindings" ]] || { say "$bindings not found"; exit 1; }

# 3. The tree, built once: a stamp records the wheels and the bindings it was built from.
stamp_text="$wheels"$'\n'"stub: $(sha256sum "$bindings" | cut -d' ' -f1)"
if [[ $force == 0 && -f "$tree_dir/COMPLETE" && "$(cat "$tree_dir/COMPLETE")" == "$stamp_text" ]]; then
  say "the toolkit in $cuda_home is complete"
  echo "$cuda_home"
  exit 0
fi
say "unpacking into $tree_dir"
rm -rf "$tree_dir"
mkdir -p "$tree_dir"
while read -r file _; do
  python3 -m zipfile -e "$wheels_dir/$file" "$tree_dir"
done <<<"$wheels"
chmod +x "$cuda_home"/bin/* "$cuda_home"/nvvm/bin/*
# Unversioned names for the linker (the wheels ship only libX.so.N).
for lib in "$cuda_home"/lib/lib*.so.*; do
  base=$(basename "$lib")
  ln -sfn "$base" "$cuda_home/lib/${base%%.so.*}.so"
done
ln -sfn lib "$cuda_home/lib64"
mkdir -p "$cuda_home/lib/stubs"
grep -oE '^pub unsafe fn cu[A-Za-z0-9_]+' "$bindings" | awk '{ print $4 }' | sort -u |
  awk 'BEGIN { print "/* Link-time stub of libcuda.so.1: every entry point fails with CUDA_ERROR_UNKNOWN. */" }
       { printf "int %s(void) { return 999; }\n", $1 }' >"$cuda_home/lib/stubs/libcuda_stub.c"
gcc -shared -fPIC -O0 -Wl,-soname,libcuda.so.1 \
  -o "$cuda_home/lib/stubs/libcuda.so" "$cuda_home/lib/stubs/libcuda_stub.c"
printf '%s' "$stamp_text" >"$tree_dir/COMPLETE"
say "toolkit in $cuda_home (stub of $(grep -c '^int cu' "$cuda_home/lib/stubs/libcuda_stub.c") driver symbols)"
echo "$cuda_home"

#!/usr/bin/env bash
# Shows that capture-agent's `cuda` feature (candle-core/cuda, candle-nn/cuda: candle-kernels' nvcc
# build and cudarc with dynamic-linking) compiles and links on a machine with no GPU and no CUDA
# toolkit installed.
#
# Everything comes from PyPI into third_party/cuda (gitignored): scripts/fetch-cuda.sh fetches the
# CUDA 13.0 wheels, pinned by sha256, and unpacks them into one toolkit tree, nvidia/cu13, with
# nvcc (the CUDA 12 nvcc wheels hold only ptxas, so they cannot build candle-kernels), and writes a
# link-time stub of the driver library libcuda.so.1, which is not on PyPI. No rpath to the stub is
# baked in, so a binary built here finds the real driver's libcuda.so.1 on a GPU machine. cuBLAS,
# cuRAND, NVRTC and cudart are the real libraries.
#
# It runs, with a target dir of its own (target/cuda-check, so the CPU builds are not rebuilt):
#   cargo check -p capture-agent --features cuda
#   cargo check -p capture-learner --features cuda
#   cargo test  -p capture-agent --features cuda --no-run          (links the test binaries)
# Cold, on 2 cores, it takes about 50 minutes: cargo resolves the build-script dependencies of
# candle-kernels differently for each of the three commands, so each builds the CUDA kernels anew
# (about 10 minutes of nvcc each); a rerun takes seconds. No GPU is needed and nothing is run.
# Set CUDA_COMPUTE_CAP to build the kernels for another GPU (default 90, H100); CARGO_BUILD_JOBS
# and CUDAFORGE_THREADS default to 1.
# Usage: scripts/check-cuda-build.sh [--force]   (--force: fetch and unpack the toolkit again)
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cuda_dir="$root/third_party/cuda"
tree_dir="$cuda_dir/root"
cuda_release="13.0"

force=0
case "${1:-}" in
  --force) force=1 ;;
  "") ;;
  *) echo "usage: $0 [--force]" >&2; exit 2 ;;
esac

say() { printf '\n== %s\n' "$*"; }

cd "$root"

# 1. The crates (cudarc's driver bindings list the symbols of the driver stub).
say "cargo fetch (crates of Cargo.lock)"
nice -n 10 cargo fetch --locked

# 2. The toolkit tree from the pinned wheels (scripts/fetch-cuda.sh; kept once built).
say "the CUDA $cuda_release toolkit (scripts/fetch-cuda.sh)"
fetch_args=(--wheels "$cuda_dir/wheels" --into "$tree_dir")
[[ $force == 1 ]] && fetch_args+=(--force)
cuda_home=$("$root/scripts/fetch-cuda.sh" "${fetch_args[@]}")
cudarc_version=$(awk '/^name = "cudarc"$/ { getline; gsub(/"/, "", $3); print $3; exit }' Cargo.lock)

# 3. The environment, for this script only.
export CUDA_HOME="$cuda_home"
export PATH="$cuda_home/bin:$PATH"
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
export CARGO_BUILD_JOBS="${CARGO_BUILD_JOBS:-1}"
export CUDAFORGE_THREADS="${CUDAFORGE_THREADS:-1}"
export CARGO_TARGET_DIR="$root/target/cuda-check"

nvcc_release=$(nvcc --version | sed -n 's/.*release \([0-9.]*\),.*/\1/p')
[[ "$nvcc_release" == "$cuda_release" ]] || { echo "nvcc reports release '$nvcc_release'" >&2; exit 1; }
say "toolkit: $(nvcc --version | grep release), CUDA_HOME=${CUDA_HOME#"$root"/}"
echo "kernels for sm_$CUDA_COMPUTE_CAP; libcuda: link-time stub of $(grep -c '^int cu' "$cuda_home/lib/stubs/libcuda_stub.c") symbols (cudarc $cudarc_version)"
echo "CARGO_BUILD_JOBS=$CARGO_BUILD_JOBS CUDAFORGE_THREADS=$CUDAFORGE_THREADS CARGO_TARGET_DIR=${CARGO_TARGET_DIR#"$root"/}"

# 4. The checks.
results=()
log="$CARGO_TARGET_DIR/check-cuda-build.log"
mkdir -p "$CARGO_TARGET_DIR"
: >"$log"
step() {
  local what=$1; shift
  say "$what: $*"
  local start=$SECONDS
  nice -n 10 "$@" 2>&1 | tee -a "$log"
  results+=("ok   $(( SECONDS - start ))s  $*")
}

step "check (no link)" cargo check --locked -p capture-agent --features cuda
step "check (no link)" cargo check --locked -p capture-learner --features cuda
step "link" cargo test --locked -p capture-agent --features cuda --no-run

say "kernels nvcc built (candle-kernels' build-script output dirs)"
for out in "$CARGO_TARGET_DIR"/debug/build/candle-kernels-*/out; do
  [[ -f "$out/libmoe.a" ]] || continue
  echo "${out#"$root"/}: $(ls "$out"/*.ptx | wc -l) PTX files, libmoe.a $(du -h "$out/libmoe.a" | cut -f1)"
done

say "linked test binaries and the CUDA libraries they need (the linker drops unused ones)"
mapfile -t binaries < <(grep -oE 'Executable .*\((.*)\)' "$log" | sed -E 's/.*\((.*)\)/\1/' | sort -u)
[[ ${#binaries[@]} -gt 0 ]] || { echo "no test binary was reported" >&2; exit 1; }
with_driver=0
for bin in "${binaries[@]}"; do
  [[ "$bin" = /* ]] || bin="$root/$bin"
  needed=$(readelf -d "$bin" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p' | { grep -E 'cuda|cublas|curand|nvrtc' || true; } | tr '\n' ' ')
  [[ "$needed" == *libcuda.so.1* ]] && with_driver=$(( with_driver + 1 ))
  echo "${bin#"$root"/}: ${needed:-(no CUDA library)}"
done
[[ $with_driver -gt 0 ]] || { echo "no test binary links libcuda.so.1" >&2; exit 1; }
results+=("ok   ${with_driver} of ${#binaries[@]} test binaries link libcuda.so.1 (the stub)")

say "summary (CUDA $cuda_release, sm_$CUDA_COMPUTE_CAP)"
printf '%s\n' "${results[@]}"

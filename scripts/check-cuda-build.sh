#!/usr/bin/env bash
# Shows that capture-agent's `cuda` feature (candle-core/cuda, candle-nn/cuda: candle-kernels' nvcc
# build and cudarc with dynamic-linking) compiles and links on a machine with no GPU and no CUDA
# toolkit installed.
#
# Everything comes from PyPI into third_party/cuda (gitignored): the CUDA 13.0 wheels, pinned by
# sha256. The CUDA 12 nvcc wheels (nvidia-cuda-nvcc-cu12) hold only ptxas, no nvcc, so they cannot
# build candle-kernels; the CUDA 13 wheels unpack into one toolkit tree, nvidia/cu13, with nvcc.
# The driver library libcuda.so is not on PyPI: the script writes a link-time stub of it
# (lib/stubs/libcuda.so, soname libcuda.so.1) exporting every cu* symbol of cudarc's driver
# bindings, each returning CUDA_ERROR_UNKNOWN. No rpath to it is baked in, so a binary built here
# finds the real driver's libcuda.so.1 on a GPU machine. cuBLAS, cuRAND, NVRTC and cudart are the
# real libraries.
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
wheels_dir="$cuda_dir/wheels"
tree_dir="$cuda_dir/root"
cuda_home="$tree_dir/nvidia/cu13"
cuda_release="13.0"

force=0
case "${1:-}" in
  --force) force=1 ;;
  "") ;;
  *) echo "usage: $0 [--force]" >&2; exit 2 ;;
esac

say() { printf '\n== %s\n' "$*"; }

# PyPI wheels of CUDA 13.0 (the versions the cuda-toolkit==13.0.2 meta-package pins).
requirements=$(cat <<'EOF'
nvidia-cuda-nvcc==13.0.88 --hash=sha256:56fe502eb77625a12f25172caa3cdddb4e4c8ba2c8c17dba44b164761b380f03
nvidia-cuda-crt==13.0.88 --hash=sha256:2c8043c7c9e02492716426e9919fc78d2c5b3b2a7a768a88e952676b08aa55a4
nvidia-nvvm==13.0.88 --hash=sha256:c5f41ffeb6466944a026dfa5317d7d85355c119bbec279205d22f1869d1054e0
nvidia-cuda-runtime==13.0.96 --hash=sha256:7f82250d7782aa23b6cfe765ecc7db554bd3c2870c43f3d1821f1d18aebf0548
nvidia-cuda-cccl==13.0.85 --hash=sha256:e0da7ad981f3a8aff08241b5bfc1af868742a63e2762f53a5171c492ef242649
nvidia-cuda-nvrtc==13.0.88 --hash=sha256:ad9b6d2ead2435f11cbb6868809d2adeeee302e9bb94bcf0539c7a40d80e8575
nvidia-curand==10.4.0.35 --hash=sha256:1aee33a5da6e1db083fe2b90082def8915f30f3248d5896bcec36a579d941bfc
nvidia-cublas==13.1.0.3 --hash=sha256:ee8722c1f0145ab246bccb9e452153b5e0515fd094c3678df50b2a0888b8b171
EOF
)
stamp_text="$requirements"$'\n'"stub: cudarc driver bindings v1"

cd "$root"

# 1. The crates (cudarc's bindings are read for the stub's symbol list).
say "cargo fetch (crates of Cargo.lock)"
nice -n 10 cargo fetch --locked
cudarc_version=$(awk '/^name = "cudarc"$/ { getline; gsub(/"/, "", $3); print $3; exit }' Cargo.lock)
[[ -n "$cudarc_version" ]] || { echo "cudarc is not in Cargo.lock" >&2; exit 1; }
cudarc_src=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/"cudarc-$cudarc_version" 2>/dev/null | head -n 1)
[[ -f "$cudarc_src/src/driver/sys/mod.rs" ]] || { echo "cudarc $cudarc_version source not found" >&2; exit 1; }

# 2. The toolkit tree, built once (a stamp records what it was built from).
if [[ $force == 1 || ! -f "$tree_dir/COMPLETE" || "$(cat "$tree_dir/COMPLETE")" != "$stamp_text" ]]; then
  say "fetching the CUDA $cuda_release wheels from PyPI into ${wheels_dir#"$root"/}"
  mkdir -p "$wheels_dir"
  req_file="$cuda_dir/requirements.txt"
  printf '%s\n' "$requirements" >"$req_file"
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
    --require-hashes -r "$req_file" -d "$wheels_dir"

  say "unpacking into ${tree_dir#"$root"/}"
  rm -rf "$tree_dir"
  mkdir -p "$tree_dir"
  while read -r spec _; do
    name=${spec%%==*}; version=${spec#*==}
    wheel=$(ls "$wheels_dir/${name//-/_}-$version-"*.whl)
    python3 -m zipfile -e "$wheel" "$tree_dir"
  done <<<"$requirements"
  chmod +x "$cuda_home"/bin/* "$cuda_home"/nvvm/bin/*

  # Unversioned names for the linker (the wheels ship only libX.so.N).
  for lib in "$cuda_home"/lib/lib*.so.*; do
    base=$(basename "$lib")
    ln -sfn "$base" "$cuda_home/lib/${base%%.so.*}.so"
  done
  ln -sfn lib "$cuda_home/lib64"

  # Link-time stub of the driver library, from the symbols cudarc links against.
  mkdir -p "$cuda_home/lib/stubs"
  grep -oE '^pub unsafe fn cu[A-Za-z0-9_]+' "$cudarc_src/src/driver/sys/mod.rs" \
    | awk '{ print $4 }' | sort -u \
    | awk 'BEGIN { print "/* Link-time stub of libcuda.so.1: every entry point fails with CUDA_ERROR_UNKNOWN. */" }
           { printf "int %s(void) { return 999; }\n", $1 }' >"$cuda_home/lib/stubs/libcuda_stub.c"
  gcc -shared -fPIC -O0 -Wl,-soname,libcuda.so.1 \
    -o "$cuda_home/lib/stubs/libcuda.so" "$cuda_home/lib/stubs/libcuda_stub.c"

  printf '%s' "$stamp_text" >"$tree_dir/COMPLETE"
else
  say "CUDA $cuda_release toolkit already unpacked in ${tree_dir#"$root"/} (--force to redo)"
fi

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

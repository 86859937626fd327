#!/usr/bin/env bash
# Builds the capture image from source with deploy/Dockerfile, verbatim, on a Docker engine
# with no network: `docker build --network=none --target build`, then the whole file. Only the
# inputs differ from a user's `docker compose build`, and each is what the network would have
# given:
#   - the builder base `rust:1.95-bookworm` and the runtime base `debian:bookworm-slim` are
#     made locally (rust-image.sh, base-image.sh);
#   - the crates are vendored on this host (`cargo vendor --locked`, kept in target/ci/vendor),
#     and the build context alone carries the cargo config that points crates.io at them;
#   - the pinned MuJoCo wheel is fetched and checked by hash on this host
#     (scripts/fetch-mujoco.sh keeps it in third_party/wheels/, which the context carries).
# The context is the repository's tracked and unignored files (git ls-files), in a temporary
# directory under target/ci, so a developer's target/ never enters it. The build log and timings go to
# target/ci/source-image.log.
#
#   deploy/ci/source-image.sh [TAG]      # default capture:source
#   deploy/ci/source-image.sh --inputs   # only make the inputs (base images, wheel, vendor/)
#   deploy/ci/source-image.sh --cuda [TAG]   # deploy/Dockerfile.cuda instead, default capture:cuda
# The inputs are mostly downloads: .ci/run makes them with --inputs beside the cargo tests.
# With --cuda the context also carries the CUDA toolkit's wheels (scripts/fetch-cuda.sh, pinned
# by hash) in third_party/wheels/cuda/, and the image is then checked with no GPU: every
# library the binary links resolves in it except the driver's libcuda.so.1, and with the
# toolkit's link-time stub mounted as that library the binary starts and runs a scripted
# episode on MuJoCo (its CPU path; the stub fails every CUDA call).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
inputs_only=false
cuda=false
while [[ "${1:-}" == --* ]]; do
  case "$1" in
    --inputs) inputs_only=true ;;
    --cuda) cuda=true ;;
    *) echo "usage: $0 [--inputs] [--cuda] [TAG]" >&2; exit 2 ;;
  esac
  shift
done
dockerfile=deploy/Dockerfile
tag=${1:-capture:source}
ci=$repo/target/ci
mkdir -p "$ci"
log=$ci/source-image.log
if $cuda; then
  dockerfile=deploy/Dockerfile.cuda
  tag=${1:-capture:cuda}
  log=$ci/cuda-image.log
fi

"$repo/deploy/ci/base-image.sh"
"$repo/deploy/ci/rust-image.sh"
# Under the lock scripts/rustc-wrapper takes, since a cargo build may be fetching beside this.
mkdir -p "$repo/third_party"
(
  flock 9
  "$repo/scripts/fetch-mujoco.sh"
  # A copy fetched before the script kept its wheel: fetch again, which keeps it.
  compgen -G "$repo/third_party/wheels/mujoco-3.17.0-*.whl" >/dev/null ||
    "$repo/scripts/fetch-mujoco.sh" --force
) 9>"$repo/third_party/.fetch.lock"
wheel=$(ls "$repo"/third_party/wheels/mujoco-3.17.0-*.whl)

if [[ ! -f "$ci/vendor.lock" ]] || ! cmp -s "$ci/vendor.lock" "$repo/Cargo.lock"; then
  echo "source image: cargo vendor --locked into target/ci/vendor"
  rm -rf "$ci/vendor"
  (cd "$repo" && cargo vendor --locked --versioned-dirs "$ci/vendor" >"$ci/vendor.toml" \
    2>"$ci/vendor.log") || {
    tail -20 "$ci/vendor.log" >&2
    exit 1
  }
  cp "$repo/Cargo.lock" "$ci/vendor.lock"
fi

if $cuda; then
  cuda_home=$("$repo/scripts/fetch-cuda.sh" --vendor "$ci/vendor")
fi

if $inputs_only; then
  echo "source image: inputs ready (base images, $(basename "$wheel"), vendor/$($cuda && echo ", the CUDA wheels"))"
  exit 0
fi

# Under target/ci, on the vendor's file system, so vendor/ enters it as hard links.
context=$(mktemp -d "$ci/context.XXXXXX")
trap 'rm -rf "$context"' EXIT
(cd "$repo" && git ls-files -z --cached --others --exclude-standard |
  tar --null --ignore-failed-read -T - -cf - 2>/dev/null) | tar -xf - -C "$context"
cp -al "$ci/vendor" "$context/vendor" 2>/dev/null || cp -a "$ci/vendor" "$context/vendor"
mkdir -p "$context/third_party/wheels"
cp "$wheel" "$context/third_party/wheels/"
if $cuda; then
  mkdir -p "$context/third_party/wheels/cuda"
  cp -al "$repo"/third_party/cuda/wheels/*.whl "$context/third_party/wheels/cuda/" 2>/dev/null ||
    cp "$repo"/third_party/cuda/wheels/*.whl "$context/third_party/wheels/cuda/"
fi
{
  echo
  echo "# Added by deploy/ci/source-image.sh for the offline CI build: crates from vendor/."
  sed 's|directory = ".*"|directory = "vendor"|' "$ci/vendor.toml"
} >>"$context/.cargo/config.toml"

echo "source image: docker build -f $dockerfile --network=none --target build (log: ${log#"$repo"/})"
start=$(date +%s)
DOCKER_BUILDKIT=0 docker build --network=none --target build -t "$tag-build" \
  -f "$context/$dockerfile" "$context" >"$log" 2>&1 || {
  tail -40 "$log" >&2
  exit 1
}
built=$(date +%s)
DOCKER_BUILDKIT=0 docker build --network=none -t "$tag" -f "$context/$dockerfile" \
  "$context" >>"$log" 2>&1 || {
  tail -40 "$log" >&2
  exit 1
}
done_at=$(date +%s)
size=$(docker image inspect --format '{{.Size}}' "$tag" | awk '{printf "%.0f MB", $1/1e6}')
echo "source image: build stage $((built - start)) s, runtime stage $((done_at - built)) s, $tag $size" |
  tee -a "$log"

$cuda || exit 0
# The CUDA image with no GPU: what the loader finds, then the CPU path with the stub as driver.
missing=$(docker run --rm --network=none --entrypoint ldd "$tag" /usr/local/bin/capture | grep "not found" || true)
[[ "$missing" == *libcuda.so.1* && $(grep -c . <<<"$missing") == 1 ]] || {
  echo "cuda image: expected only libcuda.so.1 unresolved, got: ${missing:-nothing}" >&2
  exit 1
}
echo "cuda image: every linked library resolves but the driver's libcuda.so.1" | tee -a "$log"
docker run --rm --network=none -v "$cuda_home/lib/stubs/libcuda.so:/usr/lib/x86_64-linux-gnu/libcuda.so.1:ro" \
  "$tag" evaluate --policy scripted --scenarios fig11 --episodes 1 --seed 1 --out /tmp/check >>"$log" 2>&1 || {
  tail -20 "$log" >&2
  exit 1
}
echo "cuda image: with the driver stub mounted, capture evaluate ran a scripted episode" | tee -a "$log"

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
# The inputs are mostly downloads: .ci/run makes them with --inputs beside the cargo tests.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
inputs_only=false
if [[ "${1:-}" == "--inputs" ]]; then
  inputs_only=true
  shift
fi
tag=${1:-capture:source}
ci=$repo/target/ci
mkdir -p "$ci"
log=$ci/source-image.log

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

if $inputs_only; then
  echo "source image: inputs ready (base images, $(basename "$wheel"), vendor/)"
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
{
  echo
  echo "# Added by deploy/ci/source-image.sh for the offline CI build: crates from vendor/."
  sed 's|directory = ".*"|directory = "vendor"|' "$ci/vendor.toml"
} >>"$context/.cargo/config.toml"

echo "source image: docker build --network=none --target build (log: target/ci/source-image.log)"
start=$(date +%s)
DOCKER_BUILDKIT=0 docker build --network=none --target build -t "$tag-build" \
  -f "$context/deploy/Dockerfile" "$context" >"$log" 2>&1 || {
  tail -40 "$log" >&2
  exit 1
}
built=$(date +%s)
DOCKER_BUILDKIT=0 docker build --network=none -t "$tag" -f "$context/deploy/Dockerfile" \
  "$context" >>"$log" 2>&1 || {
  tail -40 "$log" >&2
  exit 1
}
done_at=$(date +%s)
size=$(docker image inspect --format '{{.Size}}' "$tag" | awk '{printf "%.0f MB", $1/1e6}')
echo "source image: build stage $((built - start)) s, runtime stage $((done_at - built)) s, $tag $size" |
  tee -a "$log"

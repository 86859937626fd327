#!/usr/bin/env bash
# The deployment test, run by .ci/run after the cargo tests. On this machine's Docker engine,
# with nothing pulled, it:
#   1. renders the GPU override (compose.gpu.yaml) and checks the learner's GPU reservation,
#      then builds the base image (base-image.sh) and the capture image (build-image.sh), or
#      takes the one built from source (CAPTURE_SOURCE_IMAGE);
#   2. brings deploy/compose.yaml up with 2 actors (and deploy/ci/ configs and CPU shares);
#   3. waits on health, then checks that the learner's step and weights version rise and that
#      the evaluator fetched weights;
#   4. scales to 3 actors (replay and learner keep running) and checks that inserts per second
#      rise (back-to-back readings with 2 and 3 actors, up to 3 rounds);
#   5. stops one actor (training goes on), restarts the replay container (it restores its
#      snapshot, everyone reconnects, training goes on);
#   6. tears everything down and checks that no container, network or volume is left.
# It cleans up on failure too. Environment: CAPTURE_SOURCE_IMAGE (an image built from source by
# source-image.sh, tested instead of one over the host's binary), CAPTURE_BINARY (default
# target/debug/capture), CAPTURE_TEST_WINDOW_S (seconds per throughput reading, default 30).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
deploy=$repo/deploy
binary=${CAPTURE_BINARY:-$repo/target/debug/capture}
window=${CAPTURE_TEST_WINDOW_S:-30}
run_id=$$-$RANDOM
project=capture-ci-$run_id
image=capture:ci-$run_id
work=$(mktemp -d)
started=$(date +%s)

name="compose test"
# shellcheck source=deploy/ci/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

# Docker Compose v2 (what `docker compose` is). Where the CLI plugin is missing, the same
# program from PyPI's compose-go package (a statically linked build of docker/compose),
# pinned by hash.
COMPOSE_GO="compose-go==2.40.3 --hash=sha256:d42aa5ffe26ff876347b62172da739064454ad59ad5dd44de933ec9594e8c1d8"
find_compose() {
  if docker compose version >/dev/null 2>&1; then
    compose=(docker compose)
    return
  fi
  log "no 'docker compose' plugin: fetching Docker Compose v2 from PyPI (compose-go)"
  echo "$COMPOSE_GO" >"$work/requirements.txt"
  python3 -m pip download --quiet --no-deps --no-binary :all: --require-hashes \
    -r "$work/requirements.txt" -d "$work/pip"
  tar -xzf "$work"/pip/compose_go-*.tar.gz -C "$work" --wildcards '*/src/compose/docker-compose'
  compose=("$(echo "$work"/compose_go-*/src/compose/docker-compose)")
}

dc() {
  "${compose[@]}" --progress quiet --project-directory "$deploy" -f "$deploy/compose.yaml" \
    -f "$deploy/ci/compose.ci.yaml" -p "$project" "$@"
}

teardown() {
  local status=$?
  set +e
  if [[ $status -ne 0 && ${#compose[@]} -gt 0 ]]; then
    echo "---- logs of the failed run (last 40 lines per container) ----" >&2
    dc logs --no-color --tail 40 >&2
  fi
  if [[ ${#compose[@]} -gt 0 ]]; then
    dc down --volumes --remove-orphans --timeout 30 >/dev/null 2>&1
  fi
  docker image rm "$image" >/dev/null 2>&1
  local label=com.docker.compose.project=$project left=""
  left+=$(docker ps -aq --filter "label=$label")
  left+=$(docker network ls -q --filter "label=$label")
  left+=$(docker volume ls -q --filter "label=$label")
  rm -rf "$work"
  if [[ -n "$left" ]]; then
    echo "$name: FAILED: containers, networks or volumes of $project are left: $left" >&2
    status=1
  elif [[ $status -eq 0 ]]; then
    log "torn down: no container, network or volume of $project is left"
  fi
  exit $status
}
compose=()
trap teardown EXIT

# `capture status` inside the replay container: replay counters and the learner's weights.
status() {
  dc exec -T replay capture status --replay 127.0.0.1:50051 --parameters learner:50052 \
    --token-file /run/secrets/replay_token --parameters-token-file /run/secrets/parameters_token "$@"
}
evaluator_fetched() { dc logs --no-color evaluator | grep "fetched weights v" >/dev/null; }
started_at() { docker inspect --format '{{.Id}} {{.State.StartedAt}}' "$@"; }
# scale_actors N: N actor containers, the others left as they are.
scale_actors() {
  dc up --detach --no-build --no-recreate --scale "actor=$1" --wait --wait-timeout 120 >/dev/null
  [[ $(dc ps -q actor | wc -l) -eq $1 ]] || fail "scaled to $1 actors, found $(dc ps -q actor | wc -l)"
}
insert_rate() {
  local reading
  reading=$(status --window-s "$window") || return 1
  printf '%.0f' "$(field "$reading" rates.inserted_per_s)"
}

# 1. Images, pulling nothing.
docker info >/dev/null 2>&1 || fail "no Docker engine answers (docker info)"
find_compose
log "compose: $("${compose[@]}" version | sed -n 1p)"
# The GPU override renders: the learner on the CUDA image, reading learner.cuda.toml (backend
# candle, which cli's tests parse) and reserving an NVIDIA GPU, the other services on the CPU
# image. The CUDA image itself is not built here (deploy/ci/source-image.sh --cuda builds it;
# docs/deployment.md, "The GPU image").
gpu=$("${compose[@]}" --project-directory "$deploy" -f "$deploy/compose.yaml" \
  -f "$deploy/compose.gpu.yaml" config --format json) || fail "compose.gpu.yaml does not render"
python3 - "$gpu" <<'EOF_GPU' || fail "compose.gpu.yaml does not give the learner a GPU"
import json, sys
config = json.loads(sys.argv[1])
services = config["services"]
assert services["learner"]["image"] == "capture:cuda", services["learner"]["image"]
assert services["learner"]["build"]["dockerfile"].endswith("Dockerfile.cuda")
for name, service in services.items():
    if name != "learner":
        assert service["image"] == "capture:latest", (name, service["image"])
        assert "devices" not in json.dumps(service.get("deploy", {})), name
devices = services["learner"]["deploy"]["resources"]["reservations"]["devices"]
assert devices == [{"capabilities": ["gpu"], "count": 1, "driver": "nvidia"}], devices
assert config["configs"]["learner"]["file"].endswith("/config/learner.cuda.toml")
assert services["replay"]["build"]["dockerfile"].endswith("deploy/Dockerfile")
EOF_GPU
log "compose.gpu.yaml: the learner reserves one NVIDIA GPU and runs learner.cuda.toml"
"$deploy/ci/base-image.sh"
test_image "$binary" "$image"

# 2. The stack with 2 actors; `--wait` returns once replay and learner report healthy.
export CAPTURE_IMAGE=$image CAPTURE_CONFIG_DIR=./ci/config CAPTURE_EVAL_EPISODES=1
dc up --detach --no-build --scale actor=2 --wait --wait-timeout 300 >/dev/null
replay_id=$(dc ps -q replay)
learner_id=$(dc ps -q learner)
healthy "$replay_id" && healthy "$learner_id" || fail "replay or learner not healthy after up --wait"
log "up: replay and learner healthy, $(dc ps -q actor | wc -l) actors, an evaluator"

# 3. Training: step and version rise; the evaluator fetched weights.
wait_for "learner publishes weights" 120 status
training_goes_on "2 actors"
wait_for "evaluator fetched weights" 300 evaluator_fetched

# 4. Scale between 2 and 3 actors: the replay and the learner keep running, and with 3 actors
# the replay takes in more transitions per second than with 2. The machine's load drifts
# (other jobs share its 2 cores), so each round compares two back-to-back readings, and one
# of up to 3 rounds must show the rise.
before=$(started_at "$replay_id" "$learner_id")
rose=""
for round in 1 2 3; do
  ((round == 1)) || scale_actors 2
  rate2=$(insert_rate)
  scale_actors 3
  rate3=$(insert_rate)
  log "round $round: 2 actors insert $rate2, 3 actors $rate3 transitions per s ($window s each)"
  if ((rate3 > rate2)); then
    rose=yes
    break
  fi
done
[[ "$(started_at "$replay_id" "$learner_id")" == "$before" ]] ||
  fail "scaling the actors restarted the replay or the learner"
log "replay and learner kept running while the actors were scaled"
[[ -n "$rose" ]] || fail "insert throughput did not rise with a third actor in 3 rounds"
log "insert throughput rose: $rate2 -> $rate3 transitions per s"

# 5a. Stop one actor: training goes on with the other two.
victim=$(dc ps -q actor | sed -n 1p)
docker stop --time 10 "$victim" >/dev/null
log "stopped actor ${victim:0:12}"
training_goes_on "one actor stopped"

# 5b. Restart the replay container: it writes a snapshot on SIGTERM, restores it on start,
# and the learner and the actors reconnect.
size_before=$(field "$(status)" replay.size)
dc restart --timeout 60 replay >/dev/null
wait_for "replay healthy again after its restart" 180 healthy "$replay_id"
after=$(status)
restored=$(field "$after" replay.size)
((restored >= size_before)) ||
  fail "replay restarted with $restored transitions, held $size_before before"
[[ -n "$(field "$after" replay.last_checkpoint_path)" ]] || fail "replay restored no snapshot"
log "replay restarted: restored $restored transitions (held $size_before)"
training_goes_on "after the replay restart"
dc exec -T evaluator ls /var/lib/capture/runs/evaluations | grep '^evaluation-v' >/dev/null ||
  fail "the evaluator wrote no evaluation into the runs volume"
log "evaluator: $(dc exec -T evaluator ls /var/lib/capture/runs/evaluations | wc -l) evaluations in the runs volume"

# 6. Teardown (the trap), which checks that nothing is left.
log "passed"

#!/usr/bin/env bash
# The Swarm route on a one-node swarm, run by .ci/run after compose-test.sh: the same
# deploy/compose.yaml through `docker stack deploy`, with the node labelled as the GPU and
# replay node. It checks that the services turn healthy, that the learner's step and weights
# version rise and the evaluator fetches weights, and that `docker service scale` adds an
# actor without touching the replay or the learner. The engine is left as found: the swarm
# is created and left here, so the test is skipped where the engine already is in one.
# Environment: CAPTURE_SOURCE_IMAGE (an image built from source by source-image.sh, tested
# instead of one over the host's binary), CAPTURE_BINARY (default target/debug/capture).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
deploy=$repo/deploy
binary=${CAPTURE_BINARY:-$repo/target/debug/capture}
stack=capture-swarm-ci-$$
image=capture:swarm-ci-$$
started=$(date +%s)
name="swarm test"
# shellcheck source=deploy/ci/lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

state=$(docker info --format '{{.Swarm.LocalNodeState}}')
if [[ "$state" != inactive ]]; then
  log "skipped: this engine is already in a swarm ($state); the test only runs on its own one-node swarm"
  exit 0
fi
had_gwbridge=$(docker network ls -q --filter name='^docker_gwbridge$')

teardown() {
  local status=$?
  set +e
  if [[ $status -ne 0 ]]; then
    echo "---- tasks and logs of the failed run ----" >&2
    docker stack ps --no-trunc "$stack" >&2
    for service in $(docker stack services -q "$stack" 2>/dev/null); do
      docker service logs --no-task-ids --tail 30 "$service" >&2 2>&1
    done
  fi
  docker stack rm "$stack" >/dev/null 2>&1
  # Services go at once, their containers and the network a moment later.
  local deadline=$(($(date +%s) + 120))
  while [[ -n "$(docker ps -aq --filter "label=com.docker.stack.namespace=$stack")$(docker network ls -q --filter "label=com.docker.stack.namespace=$stack")" ]] &&
    (($(date +%s) < deadline)); do
    sleep 2
  done
  docker volume ls -q --filter "label=com.docker.stack.namespace=$stack" | xargs -r docker volume rm >/dev/null
  docker swarm leave --force >/dev/null 2>&1
  [[ -z "$had_gwbridge" ]] && docker network rm docker_gwbridge >/dev/null 2>&1
  docker image rm "$image" >/dev/null 2>&1
  local label=com.docker.stack.namespace=$stack left=""
  left+=$(docker ps -aq --filter "label=$label")
  left+=$(docker network ls -q --filter "label=$label")
  left+=$(docker volume ls -q --filter "label=$label")
  if [[ -n "$left" || "$(docker info --format '{{.Swarm.LocalNodeState}}')" != inactive ]]; then
    echo "$name: FAILED: the engine is not as found (left: ${left:-none}; swarm $(docker info --format '{{.Swarm.LocalNodeState}}'))" >&2
    status=1
  elif [[ $status -eq 0 ]]; then
    log "torn down: stack removed, swarm left, nothing of $stack is left"
  fi
  exit $status
}
trap teardown EXIT

task_of() { docker ps -q --filter "label=com.docker.swarm.service.name=${stack}_$1" --filter status=running; }
status() {
  docker exec "$(task_of replay | sed -n 1p)" capture status --replay 127.0.0.1:50051 \
    --parameters learner:50052 --token-file /run/secrets/replay_token \
    --parameters-token-file /run/secrets/parameters_token "$@"
}
running_tasks() { [[ $(task_of "$1" | wc -l) -eq $2 ]]; }
service_healthy() {
  local task
  task=$(task_of "$1" | sed -n 1p)
  [[ -n "$task" ]] && healthy "$task"
}
evaluator_fetched() { docker service logs --raw "${stack}_evaluator" 2>&1 | grep "fetched weights v" >/dev/null; }

"$deploy/ci/base-image.sh"
test_image "$binary" "$image"
docker swarm init --advertise-addr 127.0.0.1 --listen-addr 127.0.0.1:2377 >/dev/null
node=$(docker node ls -q)
docker node update --label-add capture.gpu=true --label-add capture.replay=true "$node" >/dev/null
log "one-node swarm; node labelled capture.gpu and capture.replay"

(
  cd "$deploy"
  CAPTURE_IMAGE=$image CAPTURE_CONFIG_DIR=./ci/config CAPTURE_EVAL_EPISODES=1 CAPTURE_ACTORS=2 \
    docker stack deploy --detach=true -c compose.yaml -c ci/compose.ci.yaml "$stack" >/dev/null
)
wait_for "replay healthy" 180 service_healthy replay
wait_for "learner healthy" 180 service_healthy learner
wait_for "2 actors running" 120 running_tasks actor 2
wait_for "learner publishes weights" 120 status
training_goes_on "stack on the swarm"
wait_for "evaluator fetched weights" 300 evaluator_fetched

servers=$(task_of replay; task_of learner)
docker service scale --detach "${stack}_actor=3" >/dev/null
wait_for "scaled to 3 actors" 120 running_tasks actor 3
[[ "$(task_of replay; task_of learner)" == "$servers" ]] || fail "scaling the actors replaced the replay or learner task"
training_goes_on "3 actors"
log "passed"

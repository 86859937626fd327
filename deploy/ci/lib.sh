# Helpers shared by compose-test.sh and swarm-test.sh (sourced). They expect `started` (the
# test's start, seconds) and `name` (the test's name, for messages), and a function `status`
# that prints `capture status` JSON of the stack under test.

log() { echo "$name [$(($(date +%s) - started)) s]: $*"; }
fail() {
  echo "$name: FAILED: $*" >&2
  exit 1
}
# field JSON PATH: one value of a JSON object, PATH like `learner.training_step`.
field() {
  python3 -c 'import json,sys
value = json.loads(sys.argv[1])
for key in sys.argv[2].split("."):
    value = value[key]
print(value)' "$1" "$2"
}
# wait_for DESCRIPTION TIMEOUT_S COMMAND...: polls COMMAND every 2 s until it succeeds.
wait_for() {
  local what=$1 timeout=$2 deadline=$(($(date +%s) + $2))
  shift 2
  until "$@" >/dev/null 2>&1; do
    (($(date +%s) < deadline)) || fail "$what: not within $timeout s"
    sleep 2
  done
  log "$what"
}
# training_past STEP VERSION: the learner is past both.
training_past() {
  local now
  now=$(status) || return 1
  (($(field "$now" learner.training_step) > $1 && $(field "$now" learner.weights_version) > $2))
}
inserted_past() {
  local now
  now=$(status) || return 1
  (($(field "$now" replay.total_inserted) > $1))
}
# training_goes_on WHAT: the learner's step and weights version and the replay's inserts all
# rise from now on.
training_goes_on() {
  local now step version inserted
  now=$(status)
  step=$(field "$now" learner.training_step)
  version=$(field "$now" learner.weights_version)
  inserted=$(field "$now" replay.total_inserted)
  wait_for "$1: learner past step $((step + 40)), version past $version" 300 \
    training_past $((step + 40)) "$version"
  wait_for "$1: replay past $inserted inserted transitions" 120 inserted_past "$inserted"
}
health_of() { docker inspect --format '{{.State.Health.Status}}' "$1"; }
healthy() { [[ "$(health_of "$1")" == healthy ]]; }
# test_image BINARY IMAGE: tags the image under test as IMAGE: the one deploy/Dockerfile built
# from source (source-image.sh) when CAPTURE_SOURCE_IMAGE names it, else the runtime stage over
# the host's BINARY (build-image.sh).
test_image() {
  if [[ -n "${CAPTURE_SOURCE_IMAGE:-}" ]]; then
    docker image inspect "$CAPTURE_SOURCE_IMAGE" >/dev/null 2>&1 ||
      fail "CAPTURE_SOURCE_IMAGE $CAPTURE_SOURCE_IMAGE is not in the local store"
    docker tag "$CAPTURE_SOURCE_IMAGE" "$2"
    log "image: $CAPTURE_SOURCE_IMAGE, built from source"
  else
    "$deploy/ci/build-image.sh" "$1" "$2"
  fi
}

# Overrides for the compose and swarm tests (deploy/ci/), on top of ../compose.yaml: every
# actor gets the same fixed share of a CPU, as it would on a machine of its own, and the
# learner and the evaluator get theirs, so that the test can see insert throughput rise when
# actors are added on a 2-core machine.
services:
  actor:
    deploy:
      resources:
        limits:
          cpus: "${CAPTURE_ACTOR_CPUS:-0.3}"
  learner:
    deploy:
      resources:
        limits:
          cpus: "${CAPTURE_LEARNER_CPUS:-0.3}"
  evaluator:
    deploy:
      resources:
        limits:
          cpus: "${CAPTURE_EVALUATOR_CPUS:-0.2}"

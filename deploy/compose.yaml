# The capture training stack: replay server, learner, actors and an evaluator.
#
#   docker compose up                    # in deploy/: builds the image from source and trains
#   docker compose up -d --scale actor=8 # more actors join; nothing else restarts
#   docker stack deploy -c compose.yaml capture   # the same file on a Docker Swarm
#
# Config comes from the TOML files in ${CAPTURE_CONFIG_DIR:-./config} (mounted as configs),
# addresses and settings from environment variables, the tokens from secrets: replay_token for
# the replay server, parameters_token for the learner's parameters service (its
# `[parameters_auth]` write token; actors and the evaluator read weights with it). Every
# server answers grpc.health.v1, which the healthchecks ask through `capture health`.

x-capture: &capture
  image: ${CAPTURE_IMAGE:-capture:latest}
  init: true
  restart: unless-stopped
  secrets:
    - replay_token
    - parameters_token
  environment: &environment
    RUST_LOG: ${RUST_LOG:-info}
    CAPTURE_METRICS_LISTEN: 0.0.0.0:9100

services:
  replay:
    <<: *capture
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command: ["replay"]
    environment:
      <<: *environment
      CAPTURE_REPLAY_CONFIG: /etc/capture/replay.toml
      CAPTURE_LISTEN: 0.0.0.0:50051
      CAPTURE_REPLAY_WRITE_TOKEN_FILE: /run/secrets/replay_token
    configs:
      - source: replay
        target: /etc/capture/replay.toml
    volumes:
      - replay-snapshots:/var/lib/capture/replay
    # Restoring a large snapshot takes a while: the service turns SERVING after it.
    healthcheck:
      test: ["CMD", "capture", "health", "127.0.0.1:50051", "--service", "capture.replay.v1.Replay"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 120s
    stop_grace_period: 60s
    deploy:
      # Swarm: clients resolve the task itself. gRPC holds long-lived HTTP/2 connections, so
      # a virtual IP would balance nothing, and it needs IPVS, which some hosts lack.
      endpoint_mode: dnsrr
      placement:
        # The snapshots volume lives on one node.
        constraints: ["node.labels.capture.replay == true"]

  learner:
    <<: *capture
    command: ["learner"]
    environment:
      <<: *environment
      CAPTURE_LEARNER_CONFIG: /etc/capture/learner.toml
      CAPTURE_LISTEN: 0.0.0.0:50052
      CAPTURE_REPLAY: ${CAPTURE_REPLAY:-replay:50051}
      CAPTURE_REPLAY_READ_TOKEN_FILE: /run/secrets/replay_token
      CAPTURE_PARAMETERS_WRITE_TOKEN_FILE: /run/secrets/parameters_token
    configs:
      - source: learner
        target: /etc/capture/learner.toml
    volumes:
      - learner-checkpoints:/var/lib/capture/checkpoints
    depends_on: [replay]
    healthcheck:
      test: ["CMD", "capture", "health", "127.0.0.1:50052", "--service", "capture.learner.v1.Parameters"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 60s
    stop_grace_period: 60s
    deploy:
      endpoint_mode: dnsrr
      placement:
        # The learner runs where the GPU is (label that node; see docs/deployment.md, "Scaling out").
        constraints: ["node.labels.capture.gpu == true"]

  actor:
    <<: *capture
    command: ["actor"]
    environment:
      <<: *environment
      CAPTURE_ACTOR_CONFIG: /etc/capture/actor.toml
      CAPTURE_REPLAY: ${CAPTURE_REPLAY:-replay:50051}
      CAPTURE_PARAMETERS: ${CAPTURE_PARAMETERS:-learner:50052}
      CAPTURE_REPLAY_WRITE_TOKEN_FILE: /run/secrets/replay_token
      CAPTURE_PARAMETERS_READ_TOKEN_FILE: /run/secrets/parameters_token
      # Every replica gets its own seed from its host name (the container id).
      CAPTURE_ACTOR_SEED: hostname
    configs:
      - source: actor
        target: /etc/capture/actor.toml
    depends_on: [replay, learner]
    deploy:
      replicas: ${CAPTURE_ACTORS:-2}
      placement:
        max_replicas_per_node: ${CAPTURE_ACTORS_PER_NODE:-8}

  evaluator:
    <<: *capture
    command: ["evaluate", "--watch", "--episodes", "${CAPTURE_EVAL_EPISODES:-10}"]
    environment:
      <<: *environment
      CAPTURE_EVALUATOR_CONFIG: /etc/capture/actor.toml
      CAPTURE_PARAMETERS: ${CAPTURE_PARAMETERS:-learner:50052}
      CAPTURE_EVALUATOR_OUT: /var/lib/capture/runs/evaluations
      CAPTURE_PARAMETERS_READ_TOKEN_FILE: /run/secrets/parameters_token
    configs:
      - source: actor
        target: /etc/capture/actor.toml
    volumes:
      - runs:/var/lib/capture/runs
    depends_on: [learner]

volumes:
  replay-snapshots:
  learner-checkpoints:
  runs:

configs:
  replay:
    file: ${CAPTURE_CONFIG_DIR:-./config}/replay.toml
  learner:
    file: ${CAPTURE_CONFIG_DIR:-./config}/learner.toml
  actor:
    file: ${CAPTURE_CONFIG_DIR:-./config}/actor.toml

secrets:
  replay_token:
    file: ${CAPTURE_TOKEN_FILE:-./secrets/replay_token}
  parameters_token:
    file: ${CAPTURE_PARAMETERS_TOKEN_FILE:-./secrets/parameters_token}

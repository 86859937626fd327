# The learner on an NVIDIA GPU: an override of compose.yaml (from deploy/):
#
#   docker compose -f compose.yaml -f compose.gpu.yaml up
#
# Every service runs the image of Dockerfile.cuda (one binary: actors and the evaluator stay
# on the CPU); the learner runs `backend = "candle"` (config/learner.cuda.toml) and reserves
# one GPU through the NVIDIA container toolkit, which must be installed on the host.
x-cuda-image: &cuda-image ${CAPTURE_IMAGE:-capture:cuda}

services:
  replay:
    image: *cuda-image
    build:
      context: ..
      dockerfile: deploy/Dockerfile.cuda
  learner:
    image: *cuda-image
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
  actor:
    image: *cuda-image
  evaluator:
    image: *cuda-image

configs:
  learner:
    file: ${CAPTURE_CONFIG_DIR:-./config}/learner.cuda.toml

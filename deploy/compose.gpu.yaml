# The learner on an NVIDIA GPU: an override of compose.yaml (from deploy/):
#
#   docker compose -f compose.yaml -f compose.gpu.yaml up
#
# The learner runs the image of Dockerfile.cuda with `backend = "candle"`
# (config/learner.cuda.toml) and reserves one GPU through the NVIDIA container toolkit, which
# must be installed on the host. The other services keep the CPU image of Dockerfile: the CUDA
# binary links the driver's libcuda.so.1, which the toolkit mounts only into a container that
# reserves a GPU, so on the CUDA image they would not start.
services:
  learner:
    image: ${CAPTURE_CUDA_IMAGE:-capture:cuda}
    build:
      context: ..
      dockerfile: deploy/Dockerfile.cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

configs:
  learner:
    file: ${CAPTURE_CONFIG_DIR:-./config}/learner.cuda.toml

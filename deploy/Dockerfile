# The capture image, built from source. From deploy/: `docker compose build` (or, from the
# repository root: `docker build -f deploy/Dockerfile -t capture:latest .`).
#
# Stage `build` compiles the release binary. The build fetches MuJoCo 3.17.0 from PyPI's
# `mujoco==3.17.0` wheel exactly as on a developer's machine (scripts/fetch-mujoco.sh, pinned
# by sha256, run by the rustc wrapper; a wheel already in third_party/wheels/ is used once its
# hash checks out); it needs python3 and curl, and crates.io and PyPI. CI runs this file
# verbatim with no network (deploy/ci/source-image.sh), on vendored crates and that wheel.
# Stage `runtime` holds only the binary, libmujoco (which links libc alone) and a user.
ARG RUST_VERSION=1.95

FROM rust:${RUST_VERSION}-bookworm AS build
# The MuJoCo fetch needs python3 and curl; installed from Debian where the base lacks them
# (the CI's offline stand-in for this base, deploy/ci/rust-image.sh, carries both).
RUN if ! command -v python3 >/dev/null || ! command -v curl >/dev/null; then \
      apt-get update \
      && apt-get install -y --no-install-recommends python3 curl ca-certificates \
      && rm -rf /var/lib/apt/lists/*; \
    fi
WORKDIR /src
COPY . .
# The image keeps symbols, not debug info: the release profile's line tables are not even
# generated here (CARGO_PROFILE_RELEASE_DEBUG=false), and the strip removes what is left.
RUN CARGO_PROFILE_RELEASE_DEBUG=false cargo build --release --locked -p capture \
 && mkdir -p /out \
 && objcopy --strip-debug target/release/capture /out/capture \
 && cp third_party/mujoco/lib/libmujoco.so.3.17.0 /out/

# Everything below is the runtime image; the test in deploy/ci/ builds this stage verbatim.
FROM debian:bookworm-slim AS runtime
# The binary's rpath points into the build tree; in the image the loader finds libmujoco
# through ld.so.cache instead.
COPY --from=build /out/libmujoco.so.3.17.0 /usr/local/lib/
RUN ldconfig \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/capture capture \
 && mkdir -p /var/lib/capture/checkpoints /var/lib/capture/replay /var/lib/capture/runs \
 && chown -R capture:capture /var/lib/capture
COPY --from=build /out/capture /usr/local/bin/capture
USER capture
WORKDIR /var/lib/capture
# gRPC: replay 50051, learner parameters 50052; Prometheus /metrics 9100.
EXPOSE 50051 50052 9100
ENTRYPOINT ["/usr/local/bin/capture"]
CMD ["--help"]

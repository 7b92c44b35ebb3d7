# One image, both binaries (`mantm`: CLI and learner server; `mantm-actor`); the shipped
# weights and the bundled plans are compiled into them (mount other weights and set
# MANTM_MODELS to override). Build from the repository root:
#   docker build -f deploy/Dockerfile -t mantm:latest .
# A GPU image (the learner then takes `--device cuda`, or MANTM_DEVICE=cuda): the backend's
# cargo feature, on a base with the CUDA runtime and NVRTC, which burn's CUDA backend loads;
# run it with the NVIDIA container runtime (`--gpus all`, or a pod's nvidia.com/gpu limit):
#   docker build -f deploy/Dockerfile --build-arg GPU=cuda \
#     --build-arg BASE=nvidia/cuda:12.6.3-runtime-ubuntu24.04 -t mantm:cuda .
# (`GPU=wgpu` builds the Vulkan backend instead; its base needs the vendor's Vulkan driver.)
ARG BASE=debian:bookworm-slim
FROM rust:1.95-bookworm AS build
ARG GPU=""
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p mantm-learner -p mantm-actor \
      ${GPU:+--features mantm-learner/$GPU,mantm-actor/$GPU} \
 && cp target/release/mantm target/release/mantm-actor /usr/local/bin/

FROM ${BASE}
RUN useradd --system --uid 10001 --create-home mantm
COPY --from=build /usr/local/bin/mantm /usr/local/bin/mantm
COPY --from=build /usr/local/bin/mantm-actor /usr/local/bin/mantm-actor
ENV MANTM_LOG_JSON=true
USER mantm
WORKDIR /home/mantm
EXPOSE 50051 9090
HEALTHCHECK --interval=15s --timeout=6s --start-period=60s CMD ["mantm", "health", "--target", "http://127.0.0.1:50051"]
ENTRYPOINT ["mantm"]
# Binds every address, so it needs MANTM_AUTH_TOKEN (at least 16 bytes); without one the
# learner refuses to start (or pass --insecure on a network you trust).
CMD ["serve", "--listen", "0.0.0.0:50051", "--metrics-listen", "0.0.0.0:9090", "--checkpoint-dir", "/home/mantm/checkpoints"]

# One image, both binaries (`mantm`: CLI and learner server; `mantm-actor`); the shipped
# weights and the bundled plans are compiled into them (mount other weights and set
# MANTM_MODELS to override). Build from the repository root:
#   docker build -f deploy/Dockerfile -t mantm:latest .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p mantm-learner -p mantm-actor \
 && cp target/release/mantm target/release/mantm-actor /usr/local/bin/

FROM debian:bookworm-slim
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

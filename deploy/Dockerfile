# One image, both binaries (`mantm`, `mantm-actor`). Build from the repository root:
#   docker build -f deploy/Dockerfile -t mantm .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p mantm-learner -p mantm-actor

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 mantm
COPY --from=build /src/target/release/mantm /usr/local/bin/mantm
COPY --from=build /src/target/release/mantm-actor /usr/local/bin/mantm-actor
USER mantm
WORKDIR /home/mantm
ENTRYPOINT ["mantm"]
CMD ["--help"]

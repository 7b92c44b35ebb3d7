# One machine: a learner and two actors. From the repository root:
#   MANTM_AUTH_TOKEN=$(openssl rand -hex 32) docker compose -f deploy/compose.yaml up --build
#   docker compose -f deploy/compose.yaml up --scale actor=4   # more actors
name: mantm
services:
  learner:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: mantm:latest
    command:
      - serve
      - --listen
      - 0.0.0.0:50051
      - --metrics-listen
      - 0.0.0.0:9090
      - --checkpoint-dir
      - /data/checkpoints
      - --run-dir
      - /data/run
    environment:
      MANTM_AUTH_TOKEN: ${MANTM_AUTH_TOKEN:?set MANTM_AUTH_TOKEN}
      MANTM_EVAL_TOKEN: ${MANTM_EVAL_TOKEN:-}
      MANTM_DASHBOARD_TOKEN: ${MANTM_DASHBOARD_TOKEN:-}
    ports:
      - "50051:50051"
      # Metrics carry no credential: this host only.
      - "127.0.0.1:9090:9090"
    volumes:
      - checkpoints:/data
    stop_grace_period: 3m
    healthcheck:
      test: ["CMD", "mantm", "health", "--target", "http://127.0.0.1:50051"]
      interval: 15s
      timeout: 6s
      start_period: 60s
  actor:
    image: mantm:latest
    entrypoint: ["mantm-actor"]
    command:
      - --learner
      - http://learner:50051
      - --envs
      - "2"
      - --agents
      - 2,3,4
    environment:
      MANTM_AUTH_TOKEN: ${MANTM_AUTH_TOKEN:?set MANTM_AUTH_TOKEN}
    depends_on:
      learner:
        condition: service_healthy
    deploy:
      replicas: 2
    healthcheck:
      disable: true
volumes:
  checkpoints:

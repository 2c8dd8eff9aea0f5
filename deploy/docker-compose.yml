# hemifarm on one Docker host: a coordinator with a named volume and N workers.
#
#   export HEMIFARM_TOKEN=$(openssl rand -hex 24)
#   docker compose -f deploy/docker-compose.yml up -d --build --scale worker=4
#   hemifarm submit tests/scenes/room.gltf --server http://localhost:8080 --wait -o room.exr
#
# Workers need only the coordinator's gRPC address; each picks its own id (its container
# hostname plus a random suffix). Workers on other machines dial the published port 50051.
name: hemifarm

x-token: &token
  # Required: compose refuses to start without it rather than run an open farm.
  HEMIFARM_TOKEN: ${HEMIFARM_TOKEN:?set HEMIFARM_TOKEN to a shared secret}

services:
  coordinator:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    # tools/ci/compose_e2e.sh runs an image built from release binaries (deploy/Dockerfile.runtime).
    image: ${HEMIFARM_IMAGE:-hemifarm:latest}
    command:
      - hemifarm
      - serve
      - --listen=0.0.0.0:8080
      - --grpc-listen=0.0.0.0:50051
      - --data-dir=/var/lib/hemifarm
      - --local-workers=0
      - --log-format=json
    environment:
      <<: *token
      RUST_LOG: info
    ports:
      - "${HEMIFARM_HTTP_PORT:-8080}:8080"     # HTTP API, dashboard, /metrics
      - "${HEMIFARM_GRPC_PORT:-50051}:50051"   # workers (gRPC)
    volumes:
      - hemifarm-data:/var/lib/hemifarm
    restart: unless-stopped
    stop_grace_period: 10s
    # The image's HEALTHCHECK probes /healthz.

  worker:
    image: ${HEMIFARM_IMAGE:-hemifarm:latest}
    depends_on:
      coordinator:
        condition: service_healthy
    command:
      - hemifarm-worker
      - --coordinator=http://coordinator:50051
      - --log-format=json
    environment:
      <<: *token
      RUST_LOG: info
      # Tile slots per container; unset = one per core the container sees.
      # HEMIFARM_SLOTS: "4"
    restart: unless-stopped
    deploy:
      replicas: ${HEMIFARM_WORKERS:-2}
    healthcheck:
      # Workers serve no HTTP; the coordinator's /v1/workers shows their health.
      disable: true

volumes:
  hemifarm-data:

# syntax=docker/dockerfile:1
#
# hemifarm: one image with both binaries (`hemifarm` = coordinator/CLI, `hemifarm-worker`).
# The benchmarks' binary (`hemifarm-bench`, which `hemifarm bench` runs) is left out: a farm
# does not need it, and without it the image has no chart library or FLIP build.
#
#   docker build -f deploy/Dockerfile -t hemifarm .
#   docker run -p 8080:8080 -p 50051:50051 -v hemifarm-data:/var/lib/hemifarm hemifarm
#
# The build context is the repository root. Nothing outside crates.io is fetched: the proto
# is compiled by protox (pure Rust) and SQLite is bundled by rusqlite (built with the C
# compiler the rust image already has).

# Any Rust >= 1.85 (edition 2024); "1" is the newest stable 1.x.
ARG RUST_VERSION=1
ARG DEBIAN_RELEASE=bookworm

# --- builder ---------------------------------------------------------------------------------
FROM rust:${RUST_VERSION}-${DEBIAN_RELEASE} AS builder
WORKDIR /src
COPY . .
# Cache mounts keep the registry and target dir between builds; the binaries are copied out
# because a cache mount is not part of the layer.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p hemifarm-coordinator -p hemifarm-worker --bins \
 && mkdir -p /out \
 && cp target/release/hemifarm target/release/hemifarm-worker /out/ \
 && strip /out/hemifarm /out/hemifarm-worker

# --- runtime ---------------------------------------------------------------------------------
FROM debian:${DEBIAN_RELEASE}-slim AS runtime
# ca-certificates: for a coordinator behind TLS; tini: reaps children and forwards SIGTERM so
# the coordinator's graceful shutdown (let the store's queue land) runs.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates tini \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 hemifarm \
 && useradd --system --uid 10001 --gid hemifarm --home-dir /var/lib/hemifarm --shell /usr/sbin/nologin hemifarm \
 && mkdir -p /var/lib/hemifarm \
 && chown hemifarm:hemifarm /var/lib/hemifarm
COPY --from=builder /out/hemifarm /out/hemifarm-worker /usr/local/bin/

USER 10001:10001
WORKDIR /var/lib/hemifarm
VOLUME ["/var/lib/hemifarm"]
EXPOSE 8080 50051
ENV RUST_LOG=info

# /healthz without curl in the image: bash's /dev/tcp speaks enough HTTP/1.0. Containers that
# run hemifarm-worker (no HTTP API) disable this (docker-compose.yml) or use their own probes
# (Kubernetes ignores HEALTHCHECK).
HEALTHCHECK --interval=15s --timeout=3s --start-period=10s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/${HEMIFARM_HTTP_PORT:-8080} && printf 'GET /healthz HTTP/1.0\\r\\nHost: localhost\\r\\n\\r\\n' >&3 && head -n1 <&3 | grep -q ' 200 '"]

ENTRYPOINT ["/usr/bin/tini", "--"]
# The coordinator listens on every interface inside the container; a pure coordinator by
# default (workers are their own containers). Override for an all-in-one box:
#   docker run ... hemifarm hemifarm serve --listen 0.0.0.0:8080 --grpc-listen 0.0.0.0:50051
CMD ["hemifarm", "serve", "--listen", "0.0.0.0:8080", "--grpc-listen", "0.0.0.0:50051", "--data-dir", "/var/lib/hemifarm", "--local-workers", "0", "--log-format", "json"]

#!/usr/bin/env bash
# The deployment, run for real: builds the runtime image from this repository's release
# binaries on a base image made from Debian packages alone, starts a coordinator and two
# workers in containers, renders a job through them and checks the EXR is byte-identical to a
# local `hemifarm render` with the same settings. Exits non-zero on any failure.
#
#   tools/ci/compose_e2e.sh            # as root (starts dockerd, installs debootstrap if needed)
#   HEMIFARM_E2E_PREBUILT=1 tools/ci/compose_e2e.sh   # with the release binaries already built
#
# No registry but Debian's is needed: the base image is `debootstrap --variant=minbase` of
# Debian bookworm (with tini and ca-certificates) turned into an image by `docker import`,
# cached as the image hemifarm-base:bookworm and the tarball $HEMIFARM_BASE_CACHE/rootfs.tar.
# The Debian mirror is the first one this machine's apt sources name (override: DEBIAN_MIRROR).
#
# The stack is started with `docker compose` from deploy/docker-compose.yml when the compose
# plugin is installed, else with plain `docker run` (same image, command and environment).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
target="${CARGO_TARGET_DIR:-$root/target}"
base_tag="hemifarm-base:bookworm"
cache="${HEMIFARM_BASE_CACHE:-/var/cache/hemifarm-base}"
image="hemifarm:e2e"
project="hemifarm-e2e-$$"
port="${HEMIFARM_E2E_PORT:-18080}"
work="$(mktemp -d)"
# The classic builder: the runtime Dockerfile needs no BuildKit feature, and the buildx plugin
# may be missing.
export DOCKER_BUILDKIT=0

say() { echo "compose_e2e: $*" >&2; }
die() { say "FAILED: $*"; exit 1; }

command -v docker >/dev/null || die "docker is not installed (apt-get install docker.io)"

# 1. A Docker daemon.
if ! docker info >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v dockerd >/dev/null; then
        say "starting dockerd (log: /tmp/hemifarm-dockerd.log)"
        nohup dockerd >/tmp/hemifarm-dockerd.log 2>&1 &
        for _ in $(seq 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
    fi
    docker info >/dev/null 2>&1 || die "no Docker daemon is reachable and none could be started (see /tmp/hemifarm-dockerd.log)"
fi

# 2. The base image, from Debian packages.
if ! docker image inspect "$base_tag" >/dev/null 2>&1; then
    if [ ! -s "$cache/rootfs.tar" ]; then
        mirror="${DEBIAN_MIRROR:-}"
        if [ -z "$mirror" ]; then
            mirror="$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)"
        fi
        if [ -z "$mirror" ]; then
            mirror="$(awk '$1 == "deb" && $2 !~ /^\[/ {print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)"
        fi
        [ -n "$mirror" ] || die "no Debian mirror found in the apt sources; set DEBIAN_MIRROR"
        if ! command -v debootstrap >/dev/null; then
            apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
        fi
        say "debootstrap bookworm from $mirror into $cache/rootfs"
        rm -rf "$cache/rootfs" && mkdir -p "$cache"
        debootstrap --variant=minbase --include=tini,ca-certificates bookworm "$cache/rootfs" "$mirror" >"$cache/debootstrap.log" 2>&1 \
            || die "debootstrap failed (see $cache/debootstrap.log)"
        rm -rf "$cache/rootfs/var/cache/apt/archives/"*.deb "$cache/rootfs/var/lib/apt/lists/"*
        tar -C "$cache/rootfs" -cf "$cache/rootfs.tar.part" . && mv "$cache/rootfs.tar.part" "$cache/rootfs.tar"
    fi
    say "importing $cache/rootfs.tar as $base_tag"
    docker import --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' "$cache/rootfs.tar" "$base_tag" >/dev/null
fi

# 3. The release binaries, and the runtime image around them. HEMIFARM_E2E_PREBUILT=1 takes
# them as they are in the target dir (CI has just built the workspace).
if [ "${HEMIFARM_E2E_PREBUILT:-0}" != 1 ]; then
    cargo build --release --locked -p hemifarm-coordinator -p hemifarm-worker --bins
fi
[ -x "$target/release/hemifarm" ] && [ -x "$target/release/hemifarm-worker" ] || die "no release binaries in $target/release"
mkdir -p "$work/ctx/bin"
cp "$target/release/hemifarm" "$target/release/hemifarm-worker" "$work/ctx/bin/"
docker build -q -f deploy/Dockerfile.runtime --build-arg "BASE_IMAGE=$base_tag" -t "$image" "$work/ctx" >/dev/null
say "image $image built on $base_tag"

# 4. Coordinator + 2 workers.
token="$(od -An -N24 -tx1 /dev/urandom | tr -d ' \n')"
compose=0
docker compose version >/dev/null 2>&1 && compose=1
cleanup() {
    if [ "$compose" = 1 ]; then
        HEMIFARM_TOKEN=x docker compose -p "$project" -f deploy/docker-compose.yml down -v >/dev/null 2>&1 || true
    else
        docker rm -f "$project-coordinator" "$project-worker-a" "$project-worker-b" >/dev/null 2>&1 || true
        docker network rm "$project" >/dev/null 2>&1 || true
        docker volume rm "$project-data" >/dev/null 2>&1 || true
    fi
    rm -rf "$work"
}
trap cleanup EXIT
if [ "$compose" = 1 ]; then
    say "starting the stack with docker compose"
    HEMIFARM_TOKEN="$token" HEMIFARM_IMAGE="$image" HEMIFARM_HTTP_PORT="$port" HEMIFARM_GRPC_PORT="$((port + 1))" HEMIFARM_WORKERS=2 \
        docker compose -p "$project" -f deploy/docker-compose.yml up -d --no-build --wait coordinator worker
else
    say "docker compose is not installed: starting the same stack with docker run"
    docker network create "$project" >/dev/null
    docker run -d --name "$project-coordinator" --network "$project" --network-alias coordinator \
        -e HEMIFARM_TOKEN="$token" -v "$project-data:/var/lib/hemifarm" -p "127.0.0.1:$port:8080" "$image" >/dev/null
    for w in a b; do
        docker run -d --name "$project-worker-$w" --network "$project" -e HEMIFARM_TOKEN="$token" \
            "$image" hemifarm-worker --coordinator=http://coordinator:50051 --log-format=json >/dev/null
    done
fi

# GET a path of the API with the token; prints the body.
api() {
    exec 3<>"/dev/tcp/127.0.0.1/$port" || return 1
    printf 'GET %s HTTP/1.0\r\nHost: localhost\r\nAuthorization: Bearer %s\r\n\r\n' "$1" "$token" >&3
    sed '1,/^\r$/d' <&3
    exec 3<&-
}
workers_with() { api /v1/workers 2>/dev/null | python3 -c "import json,sys; w=json.load(sys.stdin)['workers']; print(sum(1 for x in w if $1))" 2>/dev/null || echo 0; }
for _ in $(seq 60); do [ "$(workers_with True)" = 2 ] && break; sleep 1; done
[ "$(workers_with True)" = 2 ] || die "the two workers did not register within 60 s: $(api /v1/workers 2>&1 | head -c 500)"
say "coordinator healthy, 2 workers registered"

# 5. A job through the containers, and the same render locally.
settings=(--width 64 --height 64 --spp 8 --tile 16)
"$target/release/hemifarm" submit tests/scenes/room.gltf --server "http://127.0.0.1:$port" --token "$token" \
    "${settings[@]}" --wait --quiet -o "$work/farm.exr" >/dev/null || die "submit --wait failed"
"$target/release/hemifarm" render tests/scenes/room.gltf -o "$work/local.exr" --quiet "${settings[@]}"
busy="$(workers_with "x['tiles_done'] > 0")"
[ "$busy" = 2 ] || say "note: only $busy of the 2 workers rendered tiles"
cmp "$work/farm.exr" "$work/local.exr" || die "the farm's EXR differs from the local render"
say "OK: the containerised farm (coordinator + 2 workers, $busy of them rendered tiles) is byte-identical to hemifarm render"

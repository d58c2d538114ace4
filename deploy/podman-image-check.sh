#!/usr/bin/env bash
# Builds the Kubernetes image (deploy/k8s/Dockerfile, from the .deb) with
# podman and runs it as the StatefulSet does (uid 10001, a config mounted
# read-only, the database on a volume): checks GET /api/v1/health and
# /metrics, that the process is uid 10001, and that `podman stop` (SIGTERM)
# ends it with exit status 0 (the graceful shutdown).
#
# Needs root, podman (apt-get install podman; on this project's build VM also
# runc, see below), a few minutes and the network (apt-get in the image
# build). Not a ctest.
#   deploy/check-packaging.sh build-packaging           # makes the .deb
#   deploy/podman-image-check.sh build-packaging/moana-server_0.1.0_amd64.deb [BASE_ROOTFS]
# The Dockerfile starts FROM debian:12-slim. With BASE_ROOTFS (a debootstrap
# root, e.g. the one deploy/nspawn-boot-check.sh makes) that image is imported
# from it instead of pulled from a registry.
# MOANA_PODMAN_ARGS: extra podman flags for build and run. On the VM this
# was written on (cgroup v1 + a cgroup v2 hierarchy with a controller, and no
# CAP_SYS_RESOURCE) crun refuses to start containers; there it needs
#   MOANA_PODMAN_ARGS="--runtime runc --ulimit nofile=4096:4096 --ulimit nproc=4096:4096"
# (README.md "Operating a site" has the errors).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
deb=$(realpath "${1:?usage: podman-image-check.sh PACKAGE.deb [BASE_ROOTFS]}")
rootfs=${2:-}
read -r -a extra <<< "${MOANA_PODMAN_ARGS:-}"
say() { echo "== podman-image-check: $*"; }
fail() { echo "podman-image-check: FAIL: $*" >&2; exit 1; }
command -v podman > /dev/null || fail "no podman (apt-get install podman)"
version=$(dpkg-deb -f "$deb" Version)
image=localhost/moana-server:$version
work=$(mktemp -d /var/tmp/moana-podman.XXXXXX)
name=moana-check-$$
cleanup() {
  podman rm -f "$name" > /dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT

if [[ -n $rootfs ]]; then
  say "podman import $rootfs as docker.io/library/debian:12-slim"
  tar -C "$rootfs" --exclude=./proc --exclude=./sys --exclude=./dev -c . |
    podman import - docker.io/library/debian:12-slim > /dev/null
fi
say "podman build -f deploy/k8s/Dockerfile -t $image"
cp "$deb" "$work/"
podman build "${extra[@]}" ${rootfs:+--pull=never} -f "$root/deploy/k8s/Dockerfile" -t "$image" "$work" \
  > "$work/build.log" 2>&1 || { tail -n 30 "$work/build.log"; fail "podman build"; }
tail -n 3 "$work/build.log"

# The site: the package's example config with the database on the volume.
mkdir -p "$work/conf" "$work/data"
sed 's|^db_path = .*|db_path = /var/lib/moana/check.db|; s|^http_listen = .*|http_listen = 0.0.0.0:8080|' \
  "$root/deploy/site.example.conf" > "$work/conf/site.conf"
chmod 644 "$work/conf/site.conf"
chown 10001:10001 "$work/data"
say "podman run (uid 10001, config read-only, /var/lib/moana a volume)"
podman run "${extra[@]}" -d --name "$name" -p 127.0.0.1::8080 \
  -v "$work/conf:/etc/moana:ro" -v "$work/data:/var/lib/moana" "$image" > /dev/null ||
  fail "podman run"
port=$(podman port "$name" 8080/tcp | sed 's/.*://')
health=
for _ in $(seq 1 100); do
  health=$(curl -sf "http://127.0.0.1:$port/api/v1/health" || true)
  [[ -n $health ]] && break
  sleep 0.2
done
podman logs "$name" 2>&1 | tail -n 5
[[ $health == *writer_ok*true* ]] || fail "GET /api/v1/health: '$health'"
echo "health: $health"
curl -sf "http://127.0.0.1:$port/metrics" | grep -q '^moana_frames_total 0' || fail "/metrics"
echo "metrics: moana_frames_total 0"
user=$(podman top "$name" huser user | tail -n 1)
echo "process user (host, container): $user"
[[ $user == *10001* ]] || fail "the server does not run as uid 10001: $user"
[[ -f $work/data/check.db ]] || fail "no database on the volume"
podman stop -t 20 "$name" > /dev/null
status=$(podman inspect -f '{{.State.ExitCode}}' "$name")
podman logs "$name" 2>&1 | tail -n 2
[[ $status == 0 ]] || fail "SIGTERM: exit status $status, not 0"
say "ok: $image (podman stop: exit status 0)"

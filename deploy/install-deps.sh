#!/usr/bin/env bash
# Installs the Debian 12 packages MOANA builds and runs with. Idempotent: it
# asks apt only for what is missing. Run as root (or through sudo).
# Usage: deploy/install-deps.sh [--tests]
#   --tests: also what only the test suite uses (deploy/run-tests.sh passes
#   it; the demo does not): a real Prometheus and promtool for
#   tests/deploy/prometheus_*_test.sh, curl and jq to ask its API, lintian for
#   deploy/check-packaging.sh. Those tests skip when these are missing.
set -euo pipefail

packages=(
  build-essential cmake pkg-config git ca-certificates
  libeigen3-dev libabsl-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libopencv-video-dev libopencv-calib3d-dev
  libsqlite3-dev sqlite3
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
  libgtest-dev libgmock-dev libbenchmark-dev
  libcpp-httplib-dev nlohmann-json3-dev
)
if [[ ${1:-} == --tests ]]; then
  packages+=(prometheus curl jq lintian)
elif [[ -n ${1:-} ]]; then
  echo "usage: install-deps.sh [--tests]" >&2
  exit 2
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#packages[@]} packages already installed"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"

#!/usr/bin/env bash
# Installs what is missing, builds everything, and runs the whole test suite.
# Usage: deploy/run-tests.sh [BUILD_DIR]   (default: build)
# MOANA_WERROR=ON makes every compiler warning an error (CI sets it).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$root/build}
"$root/deploy/install-deps.sh" --tests
jobs=$(nproc 2>/dev/null || echo 2)
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DMOANA_WERROR="${MOANA_WERROR:-OFF}"
cmake --build "$build" -j"$jobs"
cd "$build"
ctest --output-on-failure -j"$jobs" --timeout 900

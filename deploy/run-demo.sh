#!/usr/bin/env bash
# The main job on a bundled default: installs what is missing, builds, renders
# a synthetic PETS-like sequence, tracks it, and scores and shows the result.
# Usage: deploy/run-demo.sh [OUT_DIR]   (default: out/demo)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/out/demo}
build=$root/build
"$root/deploy/install-deps.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release
cmake --build "$build" -j"$(nproc 2>/dev/null || echo 2)" --target moana
moana=$build/core/cli/moana
mkdir -p "$out"
seq=$out/synth-pets
if [[ ! -f $seq/seqinfo.ini ]]; then
  "$moana" synth "$seq" --preset pets --frames 200 --seed 1
fi
"$moana" track "$seq" -o "$out/synth-pets.txt"
echo
echo "== Accuracy of the tracker on $seq (2D, IoU 0.5) =="
"$moana" eval "$seq" "$out/synth-pets.txt"
echo
echo "== On the ground plane (1 m) =="
"$moana" eval "$seq" "$out/synth-pets.txt" --ground
echo
echo "Result file: $out/synth-pets.txt (MOTChallenge format: frame,id,left,top,w,h,conf,x,y,z)"

#!/usr/bin/env bash
# The table of BENCHMARKS.md "Online self-calibration in the service (issue
# 10)": every real sequence and detector we have, and generated sequences,
# tracked without their camera in 2D (`moana track --calib none`) and with
# the online self-calibration (`--calib online`: 2D for the warm-up, then the
# self-calibrated camera), scored in 2D (IoU 0.5) by `moana eval`. Prints the
# COMBINED row of each run and what the self-calibration did.
#
#   tests/bench/online_calibration.sh [BUILD_DIR] [WORK_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$root/build}
work=${2:-/tmp/moana-online-calibration}
data=$root/../shared/data
moana=$build/core/cli/moana
mkdir -p "$work"

# name seq_dir det_file(or "") [tracker flags...]
run() {
  local name=$1 seq=$2 det=$3
  shift 3
  for mode in none online; do
    local out=$work/$name-$mode.txt
    "$moana" track "$seq" -o "$out" --calib "$mode" ${det:+--det "$det"} --quiet "$@" \
      2> "$work/$name-$mode.log"
    echo "== $name $mode $*"
    grep -E "self-calibration|camera checked|WARNING|tracker [0-9.]+ fps" "$work/$name-$mode.log" \
      | sed 's/^/   /' || true
    "$moana" eval "$seq" "$out" | grep -E "^COMBINED"
  done
}

echo "# $(date -u) $(uptime)"
run pets-acf "$data/PETS09-S2L1" ""
run pets-frcnn "$data/PETS09-S2L1" "$data/PETS09-S2L1/det-frcnn/det.txt"
run tud-acf "$data/TUD-Stadtmitte" ""
run tud-frcnn "$data/TUD-Stadtmitte" "$data/TUD-Stadtmitte/det-frcnn/det.txt"
run tud-acf-w3 "$data/TUD-Stadtmitte" "" --self-calibration-s 3
run tud-frcnn-w3 "$data/TUD-Stadtmitte" "$data/TUD-Stadtmitte/det-frcnn/det.txt" \
  --self-calibration-s 3
for p in pets crossing occlusion lowfps; do
  [ -d "$work/synth-$p" ] || "$moana" synth "$work/synth-$p" --preset "$p" > /dev/null
done
run synth-pets "$work/synth-pets" ""
for p in crossing occlusion lowfps; do
  run "synth-$p-w8" "$work/synth-$p" "" --self-calibration-s 8
done
echo "# end $(date -u) $(uptime)"

#!/usr/bin/env bash
# The generalisation table of BENCHMARKS.md: MOANA with the plain command
# (`moana track SEQ -o RESULT.txt`, no flags) on every real sequence and
# detector we have and on generated sequences with other detectors and
# cameras, beside the trackers people pick instead:
#   - real data: the peers' own result files (../shared/data/peer-results),
#     best of SORT, ByteTrack and OC-SORT per metric;
#   - every sequence: our SORT re-implementation (sort_baseline_bench), the
#     only peer we can run on sequences nobody has results for.
# Scores are 2D (IoU 0.5), from `moana eval`.
#
#   tests/bench/generalisation.sh [BUILD_DIR] [WORK_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$root/build}
work=${2:-/tmp/moana-generalisation}
data=$root/../shared/data
moana=$build/core/cli/moana
sort=$build/tests/sort_baseline_bench
mkdir -p "$work"

presets=(pets tud crowd similar occlusion crossing pets-prob tud-margin grid pan shake lowfps
         highfps small large)

# "MOTA IDF1 HOTA" of RESULT against SEQ.
score() {
  "$moana" eval "$1" "$2" | awk 'NR == 3 { print $6, $8, $2 }'
}

# name seq_dir det_file(or "") peer_dir(or "")
row() {
  local name=$1 seq=$2 det=$3 peers=$4
  local det_flag=()
  [[ -n $det ]] && det_flag=(--det "$det")
  local out=$work/results/$name
  mkdir -p "$(dirname "$out")"
  "$moana" track "$seq" "${det_flag[@]}" -o "$out.moana.txt" --quiet 2> "$out.log"
  "$sort" "$seq" "${det_flag[@]}" -o "$out.sort.txt" 2>> "$out.log"
  local m s
  m=$(score "$seq" "$out.moana.txt")
  s=$(score "$seq" "$out.sort.txt")
  local best="- - -"
  if [[ -n $peers && -d $peers ]]; then
    local seqname
    seqname=$(basename "$seq")
    best=$(for f in "$peers"/{sort_py,sort_cpp,bytetrack_official,bytetrack_vb,ocsort_cpp}/"$seqname".txt; do
             [[ -f $f ]] && score "$seq" "$f"
           done | awk '{ for (i = 1; i <= 3; ++i) if (NR == 1 || $i > b[i]) b[i] = $i }
                       END { print b[1], b[2], b[3] }')
  fi
  local camera
  camera=$(grep -o "camera: [a-z-]*" "$out.log" | head -1 | cut -c9-)
  grep -q "camera was dropped" "$out.log" && camera="$camera; dropped"
  grep -q "moving camera" "$out.log" && camera="$camera; moving"
  local ma mi mh sa si sh ba bi bh
  read -r ma mi mh <<< "$m"
  read -r sa si sh <<< "$s"
  read -r ba bi bh <<< "$best"
  printf "| %s | %s / %s / %s | %s / %s / %s | %s / %s / %s | %s |\n" \
         "$name" "$ma" "$mi" "$mh" "$sa" "$si" "$sh" "$ba" "$bi" "$bh" "$camera"
}

echo "| sequence / detector | MOANA MOTA / IDF1 / HOTA | SORT (ours) | best peer (real data) | camera |"
echo "|---|---|---|---|---|"
if [[ -d $data/PETS09-S2L1 ]]; then
  for s in PETS09-S2L1 TUD-Stadtmitte; do
    row "$s/ACF" "$data/$s" "" "$data/peer-results/det"
    row "$s/FRCNN" "$data/$s" "$data/$s/det-frcnn/det.txt" "$data/peer-results/det-frcnn"
  done
else
  echo "(no ../shared/data: real sequences skipped)" >&2
fi
for p in "${presets[@]}"; do
  dir=$work/synth/$p
  [[ -f $dir/seqinfo.ini ]] || "$moana" synth "$dir" --preset "$p" --quiet --overwrite >&2
  row "synth-$p" "$dir" "" ""
done

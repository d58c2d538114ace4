#!/bin/bash
# Runs every libFuzzer target of tests/fuzz for a bounded time and prints one
# row per target (time, executions, coverage, corpus, peak RSS, result): the
# figures of BENCHMARKS.md section 12.
#
#   tests/fuzz/run_fuzzers.sh [SECONDS_PER_TARGET] [TARGET...]
#
# Builds the clang build folder build-fuzz first (MOANA_FUZZ=ON) when a
# fuzzer is missing. Corpora grow in build-fuzz/fuzz-runs/<target>/ (seeds
# from tests/fuzz/corpus/<target>/); findings go to
# build-fuzz/fuzz-runs/artifacts-<target>/. Exit status 1 when any target
# found something.
set -u
cd "$(dirname "$0")/../.."
seconds=${1:-120}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(mot_io camera image_header polygon snapshot tracker_options store_query http_api
           track_request)
fi
if [ ! -d build-fuzz ]; then
  CC=clang CXX=clang++ cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DMOANA_FUZZ=ON -DMOANA_BUILD_BENCHMARKS=OFF >/dev/null || exit 2
fi
missing=()
for t in "${targets[@]}"; do
  [ -x "build-fuzz/tests/fuzz/${t}_fuzzer" ] || missing+=("${t}_fuzzer")
done
if [ ${#missing[@]} -gt 0 ]; then
  cmake --build build-fuzz -j"$(nproc)" --target "${missing[@]}" >/dev/null || exit 2
fi
runs=build-fuzz/fuzz-runs
mkdir -p "$runs"
status=0
printf '| target | time | executions | coverage | corpus | peak RSS | result |\n|---|---|---|---|---|---|---|\n'
for t in "${targets[@]}"; do
  mkdir -p "$runs/$t" "$runs/artifacts-$t"
  log="$runs/$t.log"
  dict=()
  [ -f "tests/fuzz/corpus/$t.dict" ] && dict=(-dict="tests/fuzz/corpus/$t.dict")
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 "build-fuzz/tests/fuzz/${t}_fuzzer" \
    -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$runs/artifacts-$t/" "${dict[@]}" "$runs/$t" "tests/fuzz/corpus/$t" \
    >"$log" 2>&1
  rc=$?
  result=ok
  if [ $rc -ne 0 ]; then
    result="FOUND (exit $rc): $(grep -m1 -E 'ERROR: |runtime error|fuzz contract' "$log" | cut -c1-80)"
    status=1
  fi
  printf '| %s | %s s | %s | %s | %s | %s MB | %s |\n' "$t" "$seconds" \
    "$(grep -o 'number_of_executed_units: [0-9]*' "$log" | awk '{print $2}')" \
    "$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')" \
    "$(grep -o 'corp: [0-9]*' "$log" | tail -1 | awk '{print $2}')" \
    "$(grep -o 'peak_rss_mb: *[0-9]*' "$log" | awk '{print $2}')" "$result"
done
exit $status

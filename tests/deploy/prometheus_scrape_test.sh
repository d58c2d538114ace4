#!/usr/bin/env bash
# A real Prometheus (Debian's prometheus, run here with a scratch config and
# database, not its service) scrapes a real moana-server's /metrics every
# second, with the site's token (credentials_file), while moana-client replays
# a generated sequence through the server in real time; the test then asks
# Prometheus's HTTP API (/api/v1/query) for the series and checks them against
# what happened: the frames counter went from 0 to the number of frames, a
# rate was seen, a stream was attached and is still open, the latency
# histogram counted every frame, the store committed every stored point, the
# rejected wrong token is counted under its code; a second job without a token
# is refused (up == 0); the shipped alerting rules (deploy/prometheus/) load
# and evaluate without error, and every moana_* series they name is one the
# server exports; the separate metrics_port (which takes no token) serves the
# same counts. Skips (77) without prometheus, curl or jq.
# Usage: prometheus_scrape_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
moana=$build/core/cli/moana
server=$build/server/moana-server
client=$build/client/moana-client
rules=$src/deploy/prometheus/moana-rules.yml
for tool in prometheus curl jq; do
  if ! command -v $tool > /dev/null; then
    echo "SKIP: $tool is not installed (deploy/install-deps.sh --tests installs prometheus, curl, jq)"
    exit 77
  fi
done
# shellcheck source=tests/deploy/test_lib.sh
source "$src/tests/deploy/test_lib.sh"
test_setup prometheus_scrape TERM 40
frames=60
token=scrape-test-token

"$moana" synth "$work/seq" --preset ci --frames $frames --quiet > /dev/null
: > "$work/server.log"  # exists before the server's child shell opens it (the sed below)
"$server" --listen 127.0.0.1:0 --http-listen 127.0.0.1:0 --site lab --token "lab:$token" \
  --metrics-port 0 --workers 2 --db "$work/site.db" > "$work/server.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 150); do
  grpc_port=$(sed -n 's/^moana-server: listening on port \([0-9]*\).*/\1/p' "$work/server.log")
  http_port=$(sed -n 's/^moana-server: listening on .*web API and viewer on http port \([0-9]*\).*/\1/p' \
    "$work/server.log")
  metrics_port=$(sed -n 's/^moana-server: listening on .*metrics on http port \([0-9]*\).*/\1/p' \
    "$work/server.log")
  [[ -n $grpc_port && -n $http_port && -n $metrics_port ]] && break
  kill -0 "${pids[-1]}" 2> /dev/null || fail "moana-server exited"
  sleep 0.1
done
[[ -n $http_port ]] || fail "moana-server did not listen"

# Prometheus: a scratch config (1 s scrapes and rule evaluations), database
# and port (a random one; a start that fails, e.g. on a port in use, is
# retried on another).
printf '%s' "$token" > "$work/moana.token"
chmod 600 "$work/moana.token"
cp "$rules" "$work/moana-rules.yml"
cat > "$work/prometheus.yml" << EOF
global:
  scrape_interval: 1s
  scrape_timeout: 1s
  evaluation_interval: 1s
rule_files: [moana-rules.yml]
scrape_configs:
  - job_name: moana
    authorization: {type: Bearer, credentials_file: moana.token}
    static_configs: [{targets: ["127.0.0.1:$http_port"], labels: {site: lab}}]
  - job_name: moana-no-token
    static_configs: [{targets: ["127.0.0.1:$http_port"]}]
  - job_name: moana-metrics-port
    static_configs: [{targets: ["127.0.0.1:$metrics_port"]}]
EOF
prom_up=
for attempt in 1 2 3 4 5; do
  prom_port=$((20000 + RANDOM % 30000))
  prometheus --config.file="$work/prometheus.yml" --storage.tsdb.path="$work/tsdb" \
    --web.listen-address="127.0.0.1:$prom_port" > "$work/prometheus.log" 2>&1 &
  prom_pid=$!
  for _ in $(seq 1 300); do
    if curl -sf "http://127.0.0.1:$prom_port/-/ready" > /dev/null 2>&1; then prom_up=1; break; fi
    kill -0 $prom_pid 2> /dev/null || break
    sleep 0.1
  done
  [[ -n $prom_up ]] && break
  kill -TERM $prom_pid 2> /dev/null || true
  wait $prom_pid 2> /dev/null || true
  echo "prometheus did not start on port $prom_port (attempt $attempt)"
done
[[ -n $prom_up ]] || fail "prometheus did not start"
pids+=("$prom_pid")
api=http://127.0.0.1:$prom_port/api/v1

# The value of the instant query $1 (the first series'), or empty.
query() {
  curl -sfG "$api/query" --data-urlencode "query=$1" |
    jq -r 'if .status != "success" then error(.error) else (.data.result[0].value[1] // "") end'
}
# Waits (up to 60 s) until the query $1 has the value $2.
wait_for() {
  local v=
  for _ in $(seq 1 300); do
    v=$(query "$1") || fail "query $1"
    [[ $v == "$2" ]] && return 0
    sleep 0.2
  done
  fail "$1 is '$v', not $2 (waited 60 s)"
}
# Fails unless awk finds the value of query $1 to satisfy the condition $2 (on v).
check() {
  local v
  v=$(query "$1") || fail "query $1"
  [[ -n $v ]] || fail "no series for $1"
  awk -v v="$v" "BEGIN { exit !($2) }" || fail "$1 = $v, expected $2"
  echo "  $1 = $v"
}

# Before the replay: scraped with the token, frames_total 0.
wait_for 'up{job="moana"}' 1
wait_for 'moana_frames_total{job="moana"}' 0
wait_for 'up{job="moana-no-token"}' 0
no_token_error=$(curl -sf "$api/targets" |
  jq -r '.data.activeTargets[] | select(.labels.job == "moana-no-token") | .lastError')
echo "the scrape without a token: $no_token_error"
[[ $no_token_error == *401* ]] || fail "the scrape without a token failed with '$no_token_error', not 401"

# A replay with a wrong token is refused (errors_total{code="UNAUTHENTICATED"}),
# then the real one, in real time (10 fps: 6 s, six scrapes), left open.
"$client" replay "$work/seq" --server "127.0.0.1:$grpc_port" --token wrong-token --quiet \
  -o "$work/refused.txt" > "$work/refused.log" 2>&1 && fail "a replay with a wrong token was accepted"
"$client" replay "$work/seq" --server "127.0.0.1:$grpc_port" --token "$token" --stream-id cam1 \
  --realtime --keep-open --quiet -o "$work/result.txt" > "$work/client.log" 2>&1 ||
  fail "the replay failed"

# Prometheus has scraped the final count; the store has written every point.
wait_for 'moana_frames_total{job="moana"}' $frames
points=$("$client" query --server "127.0.0.1:$grpc_port" --token "$token" --stream cam1 \
  --format csv -o "$work/points.csv" > "$work/query.log" 2>&1 && echo $(($(wc -l < "$work/points.csv") - 1)))
((points > 0)) || fail "the server stored no points"
wait_for 'moana_store_committed_points_total{job="moana"}' "$points"
echo "Prometheus (port $prom_port) scraped moana-server (http port $http_port):"
check 'min_over_time(moana_frames_total{job="moana"}[10m])' 'v == 0'
check 'max_over_time(rate(moana_frames_total{job="moana"}[5s])[10m:1s])' 'v > 0'
check 'moana_streams_opened_total{job="moana"}' 'v == 1'
check 'moana_streams_open{job="moana"}' 'v == 1'
check 'max_over_time(moana_streams_attached{job="moana"}[10m])' 'v == 1'
check 'moana_step_latency_seconds_count{job="moana"}' "v == $frames"
check 'moana_step_latency_seconds_sum{job="moana"} / moana_step_latency_seconds_count{job="moana"}' \
  'v > 0 && v < 1'
check 'moana_step_latency_seconds_bucket{job="moana", le="+Inf"}' "v == $frames"
check 'histogram_quantile(0.5, moana_step_latency_seconds_bucket{job="moana"})' 'v > 0 && v <= 2'
check 'moana_track_cpu_seconds_total{job="moana"}' 'v > 0'
check 'moana_errors_total{job="moana", code="UNAUTHENTICATED"}' 'v == 1'
check 'moana_store_writer_up{job="moana"}' 'v == 1'
check 'moana_store_queued_points{job="moana"}' 'v == 0'
check 'moana_store_failed_points_total{job="moana"} + moana_store_rejected_full_total{job="moana"}' 'v == 0'
check 'count(moana_frames_total{job="moana", site="lab", instance="127.0.0.1:'"$http_port"'"})' 'v == 1'
wait_for 'moana_frames_total{job="moana-metrics-port"}' $frames
check 'moana_streams_open{job="moana-metrics-port"}' 'v == 1'

# The rules: loaded, evaluated (health "ok"), and their moana_* series exported.
for _ in $(seq 1 100); do
  health=$(curl -sf "$api/rules" | jq -r '[.data.groups[].rules[] | .health] | unique | join(",")')
  [[ $health == ok ]] && break
  sleep 0.2
done
nrules=$(curl -sf "$api/rules" | jq '[.data.groups[].rules[]] | length')
[[ $health == ok ]] || fail "rule health: $health; $(curl -sf "$api/rules" | jq -c '[.data.groups[].rules[] | select(.health != "ok") | {name, lastError}]')"
expected=$(grep -c '^ *- alert:' "$rules")
((nrules == expected)) || fail "Prometheus loaded $nrules rules, moana-rules.yml has $expected"
curl -sf "$api/label/__name__/values" | jq -r '.data[]' > "$work/exported.txt"
for name in $(grep -v '^ *#' "$rules" | grep -o 'moana_[a-z_]*' | sort -u); do
  grep -qx "$name" "$work/exported.txt" || fail "moana-rules.yml uses $name, which the server does not export"
done
echo "prometheus_scrape_test: ok ($nrules rules evaluate; $frames frames, $points points)"

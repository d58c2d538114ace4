#!/usr/bin/env bash
# The main job on a bundled default: installs what is missing, builds, renders
# a synthetic PETS-like sequence, starts moana-server, streams the sequence
# through it with moana-client, shows the scores of the returned track IDs and
# checks them against the offline tracker, then stops the server.
# Usage: deploy/run-demo.sh [OUT_DIR]   (default: out/demo)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/out/demo}
build=$root/build
"$root/deploy/install-deps.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release
cmake --build "$build" -j"$(nproc 2>/dev/null || echo 2)" --target moana moana-server moana-client
moana=$build/core/cli/moana
server=$build/server/moana-server
client=$build/client/moana-client
mkdir -p "$out"
seq=$out/synth-pets
if [[ ! -f $seq/seqinfo.ini ]]; then
  "$moana" synth "$seq" --preset pets --frames 200 --seed 1
fi

port=${MOANA_DEMO_PORT:-50151}
addr=127.0.0.1:$port
db=$out/demo.db
http_addr=127.0.0.1:$((port + 1))
server_args=(--listen "$addr" --site demo)
server_help=$("$server" --help 2>&1 || true)
if [[ $server_help == *--http-listen* ]]; then server_args+=(--http-listen "$http_addr"); fi
if [[ $server_help == *--db* ]]; then server_args+=(--db "$db"); fi
echo "== Starting moana-server on $addr =="
"$server" "${server_args[@]}" > "$out/server.log" 2>&1 &
server_pid=$!
trap 'kill -TERM $server_pid 2>/dev/null || true; wait $server_pid 2>/dev/null || true' EXIT
for _ in $(seq 1 50); do
  if "$client" streams --server "$addr" > /dev/null 2>&1; then break; fi
  if ! kill -0 $server_pid 2>/dev/null; then cat "$out/server.log"; exit 1; fi
  sleep 0.2
done

echo "== Streaming $seq through the server =="
"$client" replay "$seq" --server "$addr" --stream-id demo-pets -o "$out/synth-pets.txt"
echo
echo "== Streams the server knows =="
"$client" streams --server "$addr"
client_help=$("$client" --help 2>&1 || true)
if [[ " ${server_args[*]} " == *" --db "* && $client_help == *query* ]]; then
  echo
  echo "== The first stored trajectory points (SQLite: $db) =="
  "$client" query --server "$addr" --stream demo-pets --format table > "$out/query.txt"
  head -n 12 "$out/query.txt"
  echo "... $(($(wc -l < "$out/query.txt") - 1)) points in all (full table: $out/query.txt)"
fi
if [[ " ${server_args[*]} " == *" --http-listen "* ]] && command -v curl > /dev/null; then
  echo
  echo "== The web-facing store (http://$http_addr/ : viewer; /api/v1/...: JSON) =="
  curl -fsS "http://$http_addr/api/v1/tracks?stream=demo-pets&_size=3" | head -c 600
  echo
  echo
  echo "== A screenshot of the viewer =="
  # With playwright-core (found by node, or in PLAYWRIGHT_NODE_PATH),
  # tests/web/viewer_drive.mjs loads the viewer, hovers, clicks, zooms and
  # scrubs, with a screenshot of each; else Chromium's own --screenshot.
  # Neither is needed for the demo to pass.
  rm -f "$out"/viewer*.png
  if command -v chromium > /dev/null && command -v node > /dev/null; then
    if NODE_PATH=${PLAYWRIGHT_NODE_PATH:-} node -e "require.resolve('playwright-core')" \
        > /dev/null 2>&1; then
      NODE_PATH=${PLAYWRIGHT_NODE_PATH:-} timeout 120 node "$root/tests/web/viewer_drive.mjs" \
        "http://$http_addr/" "$out" > "$out/viewer-drive.log" 2>&1 ||
        echo "WARNING: the viewer drive reported errors (see $out/viewer-drive.log)" >&2
    else
      profile=$(mktemp -d)
      timeout 60 chromium --headless --no-sandbox --disable-gpu --no-first-run \
        --disable-background-networking --user-data-dir="$profile" --hide-scrollbars \
        --window-size=1280,800 --virtual-time-budget=8000 --screenshot="$out/viewer.png" \
        "http://$http_addr/" > "$out/chromium.log" 2>&1 || true
      rm -rf "$profile"
    fi
    if [[ -s $out/viewer.png ]]; then
      echo "Saved $out/viewer.png"
    else
      echo "WARNING: no screenshot was made (see $out/chromium.log or $out/viewer-drive.log)" >&2
    fi
  else
    echo "Skipped the screenshot: it needs chromium and node" \
      "(apt-get install --no-install-recommends chromium nodejs)."
  fi
fi
echo
echo "== Accuracy of the returned track IDs (2D, IoU 0.5) =="
"$moana" eval "$seq" "$out/synth-pets.txt"
echo
echo "== On the ground plane (1 m) =="
"$moana" eval "$seq" "$out/synth-pets.txt" --ground
"$moana" track "$seq" -o "$out/synth-pets.offline.txt" --quiet
if cmp -s "$out/synth-pets.txt" "$out/synth-pets.offline.txt"; then
  echo "The server's result is byte-identical to the offline 'moana track' result."
else
  echo "WARNING: the server's result differs from the offline 'moana track' result." >&2
fi
echo
echo "Result file: $out/synth-pets.txt (MOTChallenge: frame,id,left,top,w,h,conf,x,y,z)"
echo "To browse the stored trajectories: $server --site demo --db $db --http-listen $http_addr"
echo "and open http://$http_addr/ in a browser."

#!/usr/bin/env bash
# Browser check of the trajectory viewer, outside ctest: starts moana-server
# with a fresh database, replays a synthetic sequence into it, and has
# headless Chromium (Debian's `chromium`) screenshot the viewer.
#
#   tests/web/viewer_check.sh BUILD_DIR [OUT_DIR] [PRESET]
#   REPLAY_FLAGS='--calib online --self-calibration-s 8' tests/web/viewer_check.sh BUILD_DIR OUT crossing
#
# Writes OUT_DIR/viewer.png (look at it) and OUT_DIR/server.log; prints the
# time of /api/v1/trajectories for the replayed sequence. PRESET is a
# `moana synth` preset (default pets). Needs: apt-get install
# --no-install-recommends chromium. REPLAY_FLAGS go to both replays (e.g. a
# stream without a camera that self-calibrates, as above).
set -euo pipefail
build=${1:?usage: viewer_check.sh BUILD_DIR [OUT_DIR] [PRESET]}
out=${2:-/tmp/moana-viewer-check}
preset=${3:-pets}
mkdir -p "$out"
seq_dir="$out/seq-$preset"
[[ -f "$seq_dir/seqinfo.ini" ]] || "$build/core/cli/moana" synth "$seq_dir" --preset "$preset" --quiet >/dev/null
rm -f "$out/check.db" "$out/check.db-wal" "$out/check.db-shm"
http_port=${HTTP_PORT:-18080}
"$build/server/moana-server" --listen 127.0.0.1:0 --http-listen "127.0.0.1:$http_port" \
  --db "$out/check.db" >"$out/server.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null; wait $server 2>/dev/null || true' EXIT
for _ in $(seq 100); do
  grep -q "listening on port" "$out/server.log" && break
  sleep 0.1
done
grpc_port=$(sed -n 's/.*listening on port \([0-9]*\).*/\1/p' "$out/server.log" | head -1)
"$build/client/moana-client" replay "$seq_dir" --server "127.0.0.1:$grpc_port" --stream-id "$preset" \
  -o "$out/replay.txt" --quiet --no-images ${REPLAY_FLAGS:-}
sleep 1  # the last batch and the close reach the database
base="http://127.0.0.1:$http_port"
curl -s -o /dev/null -w "trajectories (all tracks, max_points=400): %{time_total} s, %{size_download} bytes\n" \
  "$base/api/v1/trajectories?max_points=400&_size=1000"
curl -s -o /dev/null -w "snapshot: %{time_total} s\n" "$base/api/v1/snapshot?t=10"
curl -s -o /dev/null -w "tracks: %{time_total} s\n" "$base/api/v1/tracks?_size=1000"
if [[ -n "${PLAYWRIGHT_NODE_PATH:-}" ]]; then
  # Interactive: hover, click, zoom, scrub, then live mode during a second
  # replay (playwright-core in PLAYWRIGHT_NODE_PATH, e.g. /tmp/pw/node_modules).
  REPLAY_CMD="'$build/client/moana-client' replay '$seq_dir' --server 127.0.0.1:$grpc_port \
    --stream-id $preset-live -o '$out/replay-live.txt' --quiet --no-images ${REPLAY_FLAGS:-}" \
    NODE_PATH="$PLAYWRIGHT_NODE_PATH" node "$(dirname "$0")/viewer_drive.mjs" "$base/" "$out"
else
  chromium --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1280,800 \
    --virtual-time-budget=8000 --screenshot="$out/viewer.png" "$base/" 2>"$out/chromium.log" || true
fi
ls -l "$out"/viewer*.png

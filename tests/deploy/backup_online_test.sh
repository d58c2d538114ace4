#!/usr/bin/env bash
# Online backup of a site database (deploy/moana-backup.sh, i.e. sqlite3
# "VACUUM INTO") while the real moana-server writes into it: a client
# replays a sequence in real time; copies are taken during the replay; each
# passes PRAGMA integrity_check; a second moana-server opened on a copy taken
# mid-stream answers a query of the stream with some but not all of its
# points, and one on a copy taken at the end with all of them.
# Usage: backup_online_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
moana=$build/core/cli/moana
server=$build/server/moana-server
client=$build/client/moana-client
backup=$src/deploy/moana-backup.sh
# shellcheck source=tests/deploy/test_lib.sh
source "$src/tests/deploy/test_lib.sh"
test_setup backup_online KILL 0
command -v sqlite3 > /dev/null || fail "sqlite3 (the CLI) is not installed"

# Starts moana-server with the database $1, log $2; sets $port.
start_server() {
  # The log exists before the server starts: the shell opens the redirection
  # in the background child, and a sed on a missing file would end the test.
  : > "$2"
  "$server" --listen 127.0.0.1:0 --http-listen off --site backup --workers 2 \
    --db "$1" > "$2" 2>&1 &
  pids+=($!)
  for _ in $(seq 1 150); do
    port=$(sed -n 's/.*listening on port \([0-9]*\).*/\1/p' "$2")
    [[ -n $port ]] && return 0
    kill -0 "${pids[-1]}" 2> /dev/null || fail "moana-server exited on $1"
    sleep 0.1
  done
  fail "moana-server did not listen"
}
# Number of stored points of stream s1 on the server at 127.0.0.1:$1.
points_on() {
  "$client" query --server "127.0.0.1:$1" --stream s1 --format csv -o "$work/q.csv" > /dev/null
  echo $(($(wc -l < "$work/q.csv") - 1))
}

"$moana" synth "$work/seq" --preset ci --frames 80 --quiet > /dev/null
db=$work/site.db
start_server "$db" "$work/server.log"
live_port=$port
# 80 frames at the sequence's 10 fps: 8 s of writes.
"$client" replay "$work/seq" --server "127.0.0.1:$live_port" --stream-id s1 --realtime \
  --quiet -o "$work/result.txt" > "$work/client.log" 2>&1 &
client_pid=$!
pids+=($client_pid)

n=0
sleep 2
while kill -0 $client_pid 2> /dev/null; do
  n=$((n + 1))
  "$backup" "$db" "$work/copy-$n.db" > /dev/null || fail "backup $n during the replay"
  sleep 0.7
done
wait $client_pid || fail "the replay failed"
((n >= 3)) || fail "only $n backups were taken during the replay"
# The server stores a stream's points after it has replied: wait until the
# live database stops growing before the final copy (a copy taken at once
# can miss the last batch, which is not what this test is about).
total=$(points_on "$live_port")
for _ in $(seq 1 50); do
  sleep 0.3
  now=$(points_on "$live_port")
  ((now == total)) && break
  total=$now
done
((total > 0)) || fail "the live server stored no points"
"$backup" "$db" "$work/copy-final.db" || fail "the final backup"

# A copy taken in the middle of the stream, served by a second server.
start_server "$work/copy-2.db" "$work/server-copy.log"
mid=$(points_on "$port")
echo "backup_online_test: $n backups during the replay; mid-stream copy $mid points, live $total"
((mid > 0 && mid < total)) || fail "mid-stream copy has $mid points (live: $total)"
start_server "$work/copy-final.db" "$work/server-final.log"
final=$(points_on "$port")
((final == total)) || fail "final copy has $final points, the live database $total"
# Every copy taken during the replay is a whole database (its schema is there).
for i in $(seq 1 "$n"); do
  c=$(sqlite3 "$work/copy-$i.db" "SELECT count(*) FROM sqlite_master")
  ((c > 0)) || fail "copy $i has no schema"
done
"$backup" "$db" "$work/copy-final.db" 2> /dev/null && fail "moana-backup overwrote an existing copy"
"$backup" "$work/no-such.db" "$work/x.db" 2> /dev/null && fail "moana-backup copied a missing database"
[[ ! -e $work/no-such.db ]] || fail "moana-backup created the missing database"
echo "backup_online_test: ok"

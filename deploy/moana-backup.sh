#!/usr/bin/env bash
# moana-backup: an online, consistent copy of a site's trajectory database
# while the server keeps writing (no moana-server RPC needed).
#   moana-backup DB OUT.db        e.g. moana-backup /var/lib/moana/lobby.db /backup/lobby-$(date +%F).db
# SQLite's VACUUM INTO reads one snapshot of the database (WAL mode: the
# server's writer goes on meanwhile) into a new, compacted file; the copy is
# checked (PRAGMA integrity_check) and renamed into place only when good.
# Exit status: 0 done, 1 failed (OUT untouched), 2 usage.
set -euo pipefail
if [[ $# -ne 2 || $1 == -h || $1 == --help ]]; then
  echo "usage: moana-backup DB OUT.db   (online copy of a moana-server database)" >&2
  exit 2
fi
db=$1
out=$2
command -v sqlite3 > /dev/null || { echo "moana-backup: sqlite3 is not installed" >&2; exit 1; }
# sqlite3 would create an empty database at a mistyped path.
[[ -f $db ]] || { echo "moana-backup: no database at '$db'" >&2; exit 1; }
[[ -e $out ]] && { echo "moana-backup: '$out' exists; not overwriting it" >&2; exit 1; }
tmp="$out.partial.$$"
trap 'rm -f "$tmp"' EXIT
quoted=${tmp//\'/\'\'}
# The writer holds its lock for one batch at a time (milliseconds): wait for it.
sqlite3 -bail -cmd ".timeout 30000" "$db" "VACUUM INTO '$quoted'"
check=$(sqlite3 -bail "$tmp" "PRAGMA integrity_check")
if [[ $check != ok ]]; then
  echo "moana-backup: the copy failed its integrity check: $check" >&2
  exit 1
fi
mv "$tmp" "$out"
trap - EXIT
echo "moana-backup: $db -> $out ($(stat -c %s "$out") bytes)"

# Shared by the deploy tests (sourced): a fresh work directory, the child
# processes to stop on exit, and a fail() that shows the logs.
#   test_setup NAME SIGNAL LOG_LINES   (LOG_LINES 0: whole logs)
# sets $work (BUILD_DIR/tests/tmp/deploy/NAME) and the array pids.
test_setup() {
  work=$build/tests/tmp/deploy/$1
  _stop_signal=$2
  _log_lines=$3
  rm -rf "$work"
  mkdir -p "$work"
  pids=()
  trap _test_cleanup EXIT
}
_test_cleanup() {
  for p in "${pids[@]}"; do kill "-$_stop_signal" "$p" 2> /dev/null || true; done
  wait 2> /dev/null || true
}
fail() {
  echo "FAIL: $*" >&2
  for f in "$work"/*.log; do
    echo "----- $f" >&2
    if ((_log_lines > 0)); then tail -n "$_log_lines" "$f" >&2; else cat "$f" >&2; fi
  done
  exit 1
}

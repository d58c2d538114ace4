#!/usr/bin/env bash
# The shipped Prometheus files (deploy/prometheus/): promtool check rules on
# the alerting rules, their unit tests (promtool test rules: each alert fires
# in its situation and a healthy site fires none), and promtool check config
# on the example scrape config (with its rule file and a token file beside it,
# as they would be in /etc/prometheus). Skips (77) without promtool (Debian:
# prometheus). prometheus_scrape_test.sh checks the rules' series against a
# real server.
# Usage: prometheus_rules_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
dir=$src/deploy/prometheus
if ! command -v promtool > /dev/null; then
  echo "SKIP: promtool is not installed (apt-get install --no-install-recommends prometheus)"
  exit 77
fi
fail() { echo "FAIL: $*" >&2; exit 1; }
work=$build/tests/tmp/deploy/prometheus_rules
rm -rf "$work"
mkdir -p "$work"

promtool check rules "$dir/moana-rules.yml" || fail "promtool check rules moana-rules.yml"
(cd "$dir" && promtool test rules moana-rules.test.yml) || fail "promtool test rules"
cp "$dir/prometheus.example.yml" "$dir/moana-rules.yml" "$work/"
: > "$work/moana.token"
promtool check config "$work/prometheus.example.yml" || fail "promtool check config"
# The rules file the config loads is the shipped one.
grep -qx '  - moana-rules.yml.*' "$work/prometheus.example.yml" || fail "the example config does not load moana-rules.yml"
echo "prometheus_rules_test: ok"

# Example Prometheus configuration scraping MOANA sites (one moana-server per
# site, see README.md "Operating a site"). /metrics is served on each server's
# http_listen port (and on metrics_port when that is set). With tokens in the
# site config /metrics needs one: give Prometheus a token of the site in a
# file only it can read (credentials_file, relative to this file: installed as
# /etc/prometheus/prometheus.yml it is /etc/prometheus/moana.token, owner
# prometheus, 0600), never on a command line.
# Checked by tests/deploy/prometheus_rules_test.sh (promtool check config, which
# needs the rules and the token file to exist).
global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - moana-rules.yml   # relative to this file

scrape_configs:
  - job_name: moana
    scrape_interval: 10s
    authorization:
      type: Bearer
      credentials_file: moana.token
    static_configs:
      - targets: ["lobby.example.internal:8080"]
        labels: {site: lobby}
      - targets: ["garden.example.internal:8080"]
        labels: {site: garden}
    # The HTTP port is plain HTTP (tls_cert is for gRPC): keep it on a trusted
    # network or put a TLS proxy in front, then scheme: https here.

  # The database disk (moana-rules.yml: MoanaDatabaseDisk*): node_exporter on
  # each site host (Debian: prometheus-node-exporter, port 9100).
  - job_name: node
    static_configs:
      - targets: ["lobby.example.internal:9100", "garden.example.internal:9100"]

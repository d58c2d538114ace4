# Unit tests of moana-rules.yml on synthetic series (promtool test rules):
# each alert fires in the situation it is for, and a healthy site fires none.
#   promtool test rules deploy/prometheus/moana-rules.test.yml
rule_files:
  - moana-rules.yml
evaluation_interval: 1m
tests:
  # A healthy site: scraped, 2 streams attached, 10 frames/s tracked, the
  # writer up and nothing rejected, one error in 20 minutes, a 3 ms p99, the
  # disk half free and not filling. No alert.
  - interval: 1m
    input_series:
      - series: 'up{job="moana", instance="lobby:8080"}'
        values: '1x30'
      - series: 'moana_streams_attached{job="moana", instance="lobby:8080"}'
        values: '2x30'
      - series: 'moana_frames_total{job="moana", instance="lobby:8080"}'
        values: '0+600x30'
      - series: 'moana_errors_total{job="moana", instance="lobby:8080", code="INVALID_ARGUMENT"}'
        values: '0x10 1x20'
      - series: 'moana_store_writer_up{job="moana", instance="lobby:8080"}'
        values: '1x30'
      - series: 'moana_store_rejected_full_total{job="moana", instance="lobby:8080"}'
        values: '0x30'
      - series: 'moana_store_sink_dropped_points_total{job="moana", instance="lobby:8080"}'
        values: '0x30'
      - series: 'moana_store_failed_points_total{job="moana", instance="lobby:8080"}'
        values: '0x30'
      - series: 'moana_step_latency_seconds_bucket{job="moana", instance="lobby:8080", le="0.005"}'
        values: '0+600x30'
      - series: 'moana_step_latency_seconds_bucket{job="moana", instance="lobby:8080", le="+Inf"}'
        values: '0+600x30'
      - series: 'node_filesystem_avail_bytes{job="node", instance="lobby:9100", mountpoint="/var/lib/moana"}'
        values: '50e9x30'
      - series: 'node_filesystem_size_bytes{job="node", instance="lobby:9100", mountpoint="/var/lib/moana"}'
        values: '100e9x30'
    alert_rule_test:
      - {eval_time: 30m, alertname: MoanaDown, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaStreamStalled, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaStoreQueueFull, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaStoreWriterDown, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaStoreWriteFailures, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaErrorRate, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaStepLatencyHigh, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaDatabaseDiskNearlyFull, exp_alerts: []}
      - {eval_time: 30m, alertname: MoanaDatabaseDiskFillsSoon, exp_alerts: []}

  # Sites in trouble: lobby's target goes away at 10m; at garden one stream
  # stays attached while frames stop at 5m, the writer's queue rejects writes
  # from 5m on and its commits fail, the writer stops at 10m, and the disk is
  # 9.5% free, shrinking by 100 MB a minute; at hall a quarter of the requests
  # fail and frames take 100-200 ms.
  - interval: 1m
    input_series:
      - series: 'up{job="moana", instance="lobby:8080"}'
        values: '1x9 0x20'
      - series: 'up{job="moana", instance="garden:8080"}'
        values: '1x30'
      - series: 'moana_streams_attached{job="moana", instance="garden:8080"}'
        values: '1x30'
      - series: 'moana_frames_total{job="moana", instance="garden:8080"}'
        values: '0+600x5 3000x25'
      - series: 'moana_store_rejected_full_total{job="moana", instance="garden:8080"}'
        values: '0x5 0+7x25'
      - series: 'moana_store_sink_dropped_points_total{job="moana", instance="garden:8080"}'
        values: '0x30'
      - series: 'moana_store_failed_points_total{job="moana", instance="garden:8080"}'
        values: '0x5 0+40x25'
      - series: 'moana_store_writer_up{job="moana", instance="garden:8080"}'
        values: '1x9 0x20'
      - series: 'moana_frames_total{job="moana", instance="hall:8080"}'
        values: '0+300x30'
      - series: 'moana_errors_total{job="moana", instance="hall:8080", code="INVALID_ARGUMENT"}'
        values: '0+60x30'
      - series: 'moana_errors_total{job="moana", instance="hall:8080", code="UNAUTHENTICATED"}'
        values: '0+40x30'
      - series: 'moana_step_latency_seconds_bucket{job="moana", instance="hall:8080", le="0.05"}'
        values: '0x30'
      - series: 'moana_step_latency_seconds_bucket{job="moana", instance="hall:8080", le="0.2"}'
        values: '0+300x30'
      - series: 'moana_step_latency_seconds_bucket{job="moana", instance="hall:8080", le="+Inf"}'
        values: '0+300x30'
      - series: 'node_filesystem_avail_bytes{job="node", instance="garden:9100", mountpoint="/var/lib/moana"}'
        values: '9.5e9-0.1e9x60'
      - series: 'node_filesystem_size_bytes{job="node", instance="garden:9100", mountpoint="/var/lib/moana"}'
        values: '100e9x60'
    alert_rule_test:
      - eval_time: 15m
        alertname: MoanaDown
        exp_alerts:
          - exp_labels: {severity: critical, job: moana, instance: "lobby:8080"}
            exp_annotations:
              summary: "moana-server lobby:8080 is not scraped"
              description: >-
                Prometheus cannot read /metrics of lobby:8080 (process down, port
                closed, or the scrape token refused: see the target's last error).
      # Frames stopped at 5m: rate over 2m is 0 from 7m, pending 2m: fires from 9m.
      - eval_time: 8m
        alertname: MoanaStreamStalled
        exp_alerts: []
      - eval_time: 10m
        alertname: MoanaStreamStalled
        exp_alerts:
          - exp_labels: {severity: warning, job: moana, instance: "garden:8080"}
            exp_annotations:
              summary: "garden:8080: 1 attached stream(s), no frame tracked"
              description: >-
                moana_streams_attached > 0 while moana_frames_total has not grown for 2
                minutes. Check `moana-client streams --server ADDR` and the clients.
      - eval_time: 4m
        alertname: MoanaStoreQueueFull
        exp_alerts: []
      - eval_time: 8m
        alertname: MoanaStoreQueueFull
        exp_alerts:
          - exp_labels: {severity: critical, job: moana, instance: "garden:8080"}
            exp_annotations:
              summary: "garden:8080: database write queue full, points dropped"
              description: >-
                moana_store_rejected_full_total or moana_store_sink_dropped_points_total
                grew in the last 5 minutes (queued now: see moana_store_queued_points).
                The disk cannot keep up.
      - eval_time: 10m
        alertname: MoanaStoreWriterDown
        exp_alerts: []
      - eval_time: 12m
        alertname: MoanaStoreWriterDown
        exp_alerts:
          - exp_labels: {severity: critical, job: moana, instance: "garden:8080"}
            exp_annotations:
              summary: "garden:8080: the database writer stopped"
              description: >-
                The trajectory database's writer accepts no writes (GET
                /api/v1/health: store.writer_ok, last_error). Under systemd the
                watchdog restarts the server.
      - eval_time: 8m
        alertname: MoanaStoreWriteFailures
        exp_alerts:
          - exp_labels: {severity: critical, job: moana, instance: "garden:8080"}
            exp_annotations:
              summary: "garden:8080: database commits failing"
              description: >-
                80 queued points could not be committed in 5 minutes (full disk or
                I/O errors: GET /api/v1/health, store.last_error).
      # 100 errors and 300 frames a minute at hall: 25% fail.
      - eval_time: 20m
        alertname: MoanaErrorRate
        exp_alerts:
          - exp_labels: {severity: warning, job: moana, instance: "hall:8080"}
            exp_annotations:
              summary: "hall:8080: 25% of requests fail"
              description: >-
                More than 5% of frames and RPCs failed over 5 minutes; the code label
                of moana_errors_total says which status codes.
      - eval_time: 20m
        alertname: MoanaStepLatencyHigh
        exp_alerts:
          - exp_labels: {severity: warning, job: moana, instance: "hall:8080"}
            exp_annotations:
              summary: "hall:8080: p99 step latency 198.5ms"
              description: >-
                The server's time per frame (decode + track) is above 40 ms at the
                99th percentile (BENCHMARKS.md section 5 for the capacity per core).
      - eval_time: 5m
        alertname: MoanaDatabaseDiskNearlyFull
        exp_alerts: []
      - eval_time: 15m
        alertname: MoanaDatabaseDiskNearlyFull
        exp_alerts:
          - exp_labels: {severity: warning, job: node, instance: "garden:9100", mountpoint: /var/lib/moana}
            exp_annotations:
              summary: "garden:9100: the database disk is 8% free"
              description: >-
                Less than 10% free on the filesystem of the trajectory database.
                Shorten the retention, move old data off (moana-backup), or grow it.
      # Losing 100 MB a minute with 9.5 GB free: empty in about 1.5 h, pending 30m.
      - eval_time: 20m
        alertname: MoanaDatabaseDiskFillsSoon
        exp_alerts: []
      - eval_time: 45m
        alertname: MoanaDatabaseDiskFillsSoon
        exp_alerts:
          - exp_labels: {severity: warning, job: node, instance: "garden:9100", mountpoint: /var/lib/moana}
            exp_annotations:
              summary: "garden:9100: the database disk fills within a day at this rate"

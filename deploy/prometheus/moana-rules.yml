# Example Prometheus alerting rules for MOANA sites (moana-server's /metrics,
# see server/metrics.h and TrackerServiceImpl::RenderMetrics). Load it from
# prometheus.yml (rule_files, see prometheus.example.yml beside it) and route
# the alerts with your Alertmanager. Checked by tests/deploy/prometheus_rules_test.sh:
#   promtool check rules deploy/prometheus/moana-rules.yml
#   promtool test rules deploy/prometheus/moana-rules.test.yml
# and tests/deploy/prometheus_scrape_test.sh checks that every moana_* series
# named here is one a real moana-server exports.
#
# Every moana_* series is per server process (labels job, instance and what the
# scrape config adds, e.g. site): the server exports no per-stream series, so
# "a stream stalled" below means "streams are attached and no frame at all is
# tracked"; one stalled camera among working ones is not visible here (use
# GET /api/v1/streams or `moana-client streams`).
#
# The disk: moana-server exports no database size. MoanaDatabaseDiskNearlyFull
# and MoanaDatabaseDiskFillsSoon use node_exporter's filesystem series (Debian:
# prometheus-node-exporter) for the filesystem that holds db_path; set the
# mountpoint to yours (on Kubernetes use kubelet_volume_stats_available_bytes
# of the PVC instead). When the disk is full (or the database reaches its
# page cap) the writer's commits fail: MoanaStoreWriteFailures fires.
groups:
  - name: moana
    rules:
      - alert: MoanaDown
        expr: up{job="moana"} == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "moana-server {{ $labels.instance }} is not scraped"
          description: >-
            Prometheus cannot read /metrics of {{ $labels.instance }} (process
            down, port closed, or the scrape token refused: see the target's
            last error).

      - alert: MoanaStreamStalled
        # Streams have a Track call attached but no frame has been tracked
        # for 2 minutes: a client that holds its call without sending, or
        # workers that do not progress.
        expr: moana_streams_attached > 0 and rate(moana_frames_total[2m]) == 0
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: {{ $value }} attached stream(s), no frame tracked"
          description: >-
            moana_streams_attached > 0 while moana_frames_total has not grown for
            2 minutes. Check `moana-client streams --server ADDR` and the clients.

      - alert: MoanaStoreQueueFull
        # The database writer's queue refused writes (its bound was reached:
        # the disk is slower than the streams) or the server could not queue
        # a stream's points: those points are not stored.
        expr: >-
          increase(moana_store_rejected_full_total[5m]) > 0
          or increase(moana_store_sink_dropped_points_total[5m]) > 0
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: database write queue full, points dropped"
          description: >-
            moana_store_rejected_full_total or moana_store_sink_dropped_points_total
            grew in the last 5 minutes (queued now:
            see moana_store_queued_points). The disk cannot keep up.

      - alert: MoanaStoreWriterDown
        expr: moana_store_writer_up == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: the database writer stopped"
          description: >-
            The trajectory database's writer accepts no writes (GET
            /api/v1/health: store.writer_ok, last_error). Under systemd the
            watchdog restarts the server.

      - alert: MoanaStoreWriteFailures
        # Commits that failed: a full disk, the page cap (max_page_count), I/O errors.
        expr: increase(moana_store_failed_points_total[5m]) > 0
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: database commits failing"
          description: >-
            {{ $value }} queued points could not be committed in 5 minutes (full
            disk or I/O errors: GET /api/v1/health, store.last_error).

      - alert: MoanaErrorRate
        # Rejected frames and failed RPCs (all codes, including
        # UNAUTHENTICATED) per frame or error, over 5 minutes.
        expr: >-
          sum without (code) (rate(moana_errors_total[5m]))
          / (sum without (code) (rate(moana_errors_total[5m])) + rate(moana_frames_total[5m]))
          > 0.05
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: {{ $value | humanizePercentage }} of requests fail"
          description: >-
            More than 5% of frames and RPCs failed over 5 minutes; the code
            label of moana_errors_total says which status codes.

      - alert: MoanaStepLatencyHigh
        # 99th percentile of the server's time per frame above a 25 fps
        # frame budget (40 ms): the streams fall behind real time.
        # (No frames: the quantile is NaN and the comparison false.)
        expr: histogram_quantile(0.99, rate(moana_step_latency_seconds_bucket[5m])) > 0.04
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: p99 step latency {{ $value | humanizeDuration }}"
          description: >-
            The server's time per frame (decode + track) is above 40 ms at the
            99th percentile (BENCHMARKS.md section 5 for the capacity per core).

      - alert: MoanaDatabaseDiskNearlyFull
        # node_exporter; set mountpoint to the filesystem holding db_path.
        expr: >-
          node_filesystem_avail_bytes{mountpoint="/var/lib/moana"}
          / node_filesystem_size_bytes{mountpoint="/var/lib/moana"} < 0.10
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: the database disk is {{ $value | humanizePercentage }} free"
          description: >-
            Less than 10% free on the filesystem of the trajectory database.
            Shorten the retention, move old data off (moana-backup), or grow it.

      - alert: MoanaDatabaseDiskFillsSoon
        expr: predict_linear(node_filesystem_avail_bytes{mountpoint="/var/lib/moana"}[6h], 24 * 3600) < 0
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: the database disk fills within a day at this rate"

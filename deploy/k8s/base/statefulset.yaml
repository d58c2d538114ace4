apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: moana-server
spec:
  serviceName: moana-server-headless
  # Never more than one: the process is the only writer of the site database
  # and keeps the streams' tracker state in memory. More sites = more
  # StatefulSets (one overlay each), not more replicas.
  replicas: 1
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/component: server
    spec:
      # The graceful drain: preStop (5 s, so that the Services stop sending
      # new calls here first), then SIGTERM: open streams answer their
      # in-flight frame within shutdown_deadline_s (5 s in site.conf), get a
      # final snapshot, the database is flushed, exit 0. 5 + 5 + a margin of
      # 20 s for the snapshot and flush on a slow volume; after that, SIGKILL
      # (which loses only what came after each stream's last snapshot).
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001      # the image's moana user (deploy/k8s/Dockerfile)
        runAsGroup: 10001
        fsGroup: 10001        # the PVC is writable by it
        seccompProfile:
          type: RuntimeDefault
      # The config the server reads is the ConfigMap's site.conf followed by
      # the Secret's tokens.conf (token = SITE:TOKEN lines), joined here so
      # that the tokens are never on a command line or in the ConfigMap.
      initContainers:
        - name: config
          image: moana-server
          command: ["/bin/sh", "-c"]
          args:
            - cat /etc/moana/site/site.conf /etc/moana/secret/tokens.conf > /run/moana/site.conf &&
              chmod 0600 /run/moana/site.conf
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          resources:
            requests: {cpu: 10m, memory: 16Mi}
            limits: {cpu: 100m, memory: 32Mi}
          volumeMounts:
            - {name: site-config, mountPath: /etc/moana/site, readOnly: true}
            - {name: secrets, mountPath: /etc/moana/secret, readOnly: true}
            - {name: run, mountPath: /run/moana}
      containers:
        - name: moana-server
          image: moana-server
          args: ["--config", "/run/moana/site.conf"]
          env:
            # The root filesystem is read-only: SQLite's temporary files
            # (large sorts, VACUUM INTO of moana-backup) go to the /tmp volume.
            - {name: SQLITE_TMPDIR, value: /tmp}
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: http, containerPort: 8080, protocol: TCP}
          # GET /api/v1/health of the web store (server/http/api.cc): no token
          # needed, 200 while the HTTP server answers; it reports the
          # database writer in its body.
          startupProbe:
            httpGet: {path: /api/v1/health, port: http}
            periodSeconds: 2
            failureThreshold: 60      # up to 2 min to open a large database
          readinessProbe:
            httpGet: {path: /api/v1/health, port: http}
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet: {path: /api/v1/health, port: http}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                command: ["/bin/sleep", "5"]
          # From BENCHMARKS.md section 5 (load_bench, 768x576 JPEG frames at
          # 25 fps per stream, 2 tracking workers): server VmRSS 81 MB at 1
          # stream, 202 MB at 16, 526-530 MB at 64 (max_streams' default);
          # 16 streams at 25 fps (398 frames/s) kept 2 cores busy and 64 streams
          # saturated them. Requests fit the 16-stream design load; the memory
          # limit fits max_streams = 64 plus SQLite's page cache. Scale both
          # with max_streams in the site config (about 7.5 MB per stream).
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "4"
              memory: 768Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - {name: data, mountPath: /var/lib/moana}
            - {name: run, mountPath: /run/moana, readOnly: true}
            - {name: tls, mountPath: /etc/moana/tls, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: site-config
          configMap:
            name: moana-server-config
        - name: secrets
          secret:
            secretName: moana-server-secrets
            defaultMode: 0400
        # The server's TLS certificate and key (tls.crt, tls.key; kubectl
        # create secret tls moana-server-tls ...). Optional: a site config
        # without tls_cert does not need it.
        - name: tls
          secret:
            secretName: moana-server-tls
            optional: true
            defaultMode: 0400
        - name: run
          emptyDir:
            medium: Memory
            sizeLimit: 1Mi
        - name: tmp
          emptyDir:
            sizeLimit: 2Gi
  # The SQLite database and its -wal/-shm files. BENCHMARKS.md section 6:
  # about 80 bytes per stored point; size it for points/s x retention.
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi

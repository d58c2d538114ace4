# The StatefulSet's governing (headless) Service: a stable DNS name
# moana-server-0.moana-server-headless.<namespace>.svc for the one pod.
apiVersion: v1
kind: Service
metadata:
  name: moana-server-headless
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/component: server
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: http, port: 8080, targetPort: http}
---
# gRPC (moana.v1.TrackerService): the cameras' clients connect here.
# Long-lived streams: a client reconnects (moana-client replay --reconnect)
# across a restart and resumes after the frame the server kept.
apiVersion: v1
kind: Service
metadata:
  name: moana-server-grpc
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/component: server
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: grpc}
---
# HTTP: the read-only web API (/api/v1), /metrics and the viewer.
apiVersion: v1
kind: Service
metadata:
  name: moana-server-http
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "8080"
    prometheus.io/path: /metrics
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/component: server
  ports:
    - {name: http, port: 8080, targetPort: http, appProtocol: http}

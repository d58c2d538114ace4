#!/usr/bin/env python3
"""Offline checks of a rendered site overlay (kubectl kustomize output on stdin).

kubectl apply --dry-run=client still needs an API server for its REST
mapping, so without a cluster this checks what the deployment relies on:
one replica with a PVC, probes on GET /api/v1/health, a grace period that
covers preStop + the server's shutdown deadline, resources, the ConfigMap's
addresses and db_path, the Secret, the Services' selectors and ports.
Exit status 0 when all hold; otherwise each failure is printed.
"""
import re
import sys

import yaml

errors = []


def check(cond, what):
    if not cond:
        errors.append(what)


docs = [d for d in yaml.safe_load_all(sys.stdin) if d]
for d in docs:
    check(d.get("apiVersion") and d.get("kind") and d.get("metadata", {}).get("name"),
          f"document without apiVersion/kind/metadata.name: {str(d)[:80]}")
by_kind = {}
for d in docs:
    by_kind.setdefault(d["kind"], []).append(d)

sts_list = by_kind.get("StatefulSet", [])
check(len(sts_list) == 1, f"want one StatefulSet, got {len(sts_list)}")
sts = sts_list[0]
spec = sts["spec"]
check(spec.get("replicas") == 1, "StatefulSet replicas must be 1 (single SQLite writer)")
pod = spec["template"]["spec"]
labels = spec["template"]["metadata"]["labels"]
check(all(labels.get(k) == v for k, v in spec["selector"]["matchLabels"].items()),
      "StatefulSet selector does not match its pod labels")
server = next(c for c in pod["containers"] if c["name"] == "moana-server")
ports = {p["name"]: p["containerPort"] for p in server["ports"]}
check(ports == {"grpc": 50051, "http": 8080}, f"container ports {ports}")
for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
    get = server.get(probe, {}).get("httpGet", {})
    check(get.get("path") == "/api/v1/health" and get.get("port") == "http",
          f"{probe} is not GET /api/v1/health on port http")
res = server.get("resources", {})
for k in ("requests", "limits"):
    check("cpu" in res.get(k, {}) and "memory" in res.get(k, {}), f"resources.{k} incomplete")
pre = server.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
pre_s = int(pre[-1]) if pre and pre[-1].isdigit() else 0
check(pre_s > 0, "no preStop sleep")
mounts = {m["name"]: m["mountPath"] for m in server["volumeMounts"]}
volumes = {v["name"]: v for v in pod["volumes"]}
claims = {c["metadata"]["name"] for c in spec.get("volumeClaimTemplates", [])}
for c in pod["containers"] + pod.get("initContainers", []):
    for m in c["volumeMounts"]:
        check(m["name"] in volumes or m["name"] in claims,
              f"{c['name']} mounts undefined volume {m['name']}")
check("data" in claims and mounts.get("data") == "/var/lib/moana", "no PVC 'data' at /var/lib/moana")

cms = {d["metadata"]["name"]: d for d in by_kind.get("ConfigMap", [])}
cm = cms.get(volumes["site-config"]["configMap"]["name"])
check(cm is not None, "the site-config volume names no ConfigMap of the output")
conf = {}
for line in (cm or {}).get("data", {}).get("site.conf", "").splitlines():
    m = re.match(r"\s*([a-z_.-]+)\s*=\s*(.*?)\s*$", line)
    if m and not line.lstrip().startswith("#"):
        conf[m.group(1)] = m.group(2)
check(conf.get("listen") == "0.0.0.0:50051", f"site.conf listen {conf.get('listen')}")
check(conf.get("http_listen") == "0.0.0.0:8080", f"site.conf http_listen {conf.get('http_listen')}")
check(conf.get("db_path", "").startswith("/var/lib/moana/"), "site.conf db_path not on the PVC")
check("token" not in conf, "tokens belong in the Secret, not the ConfigMap")
deadline = float(conf.get("shutdown_deadline_s", "5"))
grace = pod.get("terminationGracePeriodSeconds", 30)
check(grace >= pre_s + deadline + 10,
      f"terminationGracePeriodSeconds {grace} < preStop {pre_s} + shutdown_deadline_s "
      f"{deadline} + 10 s for snapshot and flush")

secrets = {d["metadata"]["name"]: d for d in by_kind.get("Secret", [])}
check(volumes["secrets"]["secret"]["secretName"] in secrets, "the secrets volume names no Secret")

svc_ports = {}
for svc in by_kind.get("Service", []):
    sel = svc["spec"].get("selector", {})
    check(sel and all(labels.get(k) == v for k, v in sel.items()),
          f"Service {svc['metadata']['name']} selects no pod of the StatefulSet")
    for p in svc["spec"]["ports"]:
        svc_ports.setdefault(p["name"], set()).add(p["port"])
check(svc_ports.get("grpc") == {50051} and svc_ports.get("http") == {8080},
      f"Service ports {svc_ports}")
check(any(s["metadata"]["name"] == spec["serviceName"] for s in by_kind.get("Service", [])),
      "serviceName names no Service")

for e in errors:
    print("check_manifests:", e, file=sys.stderr)
if not errors:
    print(f"check_manifests: ok ({len(docs)} objects, namespace "
          f"{sts['metadata'].get('namespace')}, grace {grace} s >= {pre_s} + {deadline:g} + 10)")
sys.exit(1 if errors else 0)

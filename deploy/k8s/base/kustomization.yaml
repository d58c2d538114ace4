# MOANA on Kubernetes: one site = one StatefulSet with one replica (the server
# is the single writer of its SQLite database), its PVC, Services for gRPC and
# HTTP. An overlay per site (overlays/<site>) adds the namespace, the site
# config (ConfigMap), the tokens (Secret) and the image.
#   kubectl kustomize deploy/k8s/overlays/lobby | kubectl apply -f -
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: moana-server
      app.kubernetes.io/part-of: moana
    includeSelectors: true
resources:
  - statefulset.yaml
  - services.yaml

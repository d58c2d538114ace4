# Site "lobby": its own namespace, config, tokens and database volume.
#   kubectl create secret tls moana-server-tls -n moana-lobby --cert=server.crt --key=server.key
#   kubectl kustomize deploy/k8s/overlays/lobby | kubectl apply -f -
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: moana-lobby
resources:
  - namespace.yaml
  - ../../base
labels:
  - pairs:
      moana.example/site: lobby
    includeSelectors: false
images:
  - name: moana-server
    newName: registry.example/moana/moana-server   # built by deploy/k8s/Dockerfile
    newTag: "0.1.0"
configMapGenerator:
  - name: moana-server-config
    files:
      - site.conf
secretGenerator:
  # token = lobby:TOKEN lines (see site.conf). Replace the placeholder before
  # applying, or create the Secret out of band and delete this generator.
  - name: moana-server-secrets
    files:
      - tokens.conf

# Site "garage": its own namespace, config, tokens and database volume.
#   kubectl create secret tls moana-server-tls -n moana-garage --cert=server.crt --key=server.key
#   kubectl kustomize deploy/k8s/overlays/garage | kubectl apply -f -
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: moana-garage
resources:
  - namespace.yaml
  - ../../base
labels:
  - pairs:
      moana.example/site: garage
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
  # token = garage:TOKEN lines (see site.conf). Replace the placeholder before
  # applying, or create the Secret out of band and delete this generator.
  - name: moana-server-secrets
    files:
      - tokens.conf

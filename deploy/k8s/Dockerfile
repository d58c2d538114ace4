# The moana-server image for deploy/k8s: Debian 12 with the package built by
#   cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr
#   cmake --build build && (cd build && cpack -G DEB)
# Build from the build directory:
#   docker build -f ../deploy/k8s/Dockerfile -t registry.example/moana/moana-server:0.1.0 .
# (or podman build, the same arguments; deploy/podman-image-check.sh builds and runs it).
FROM debian:12-slim
# A fixed uid/gid (the pod's runAsUser/fsGroup); the package's postinst
# finds the user and keeps it.
RUN groupadd --system --gid 10001 moana && \
    useradd --system --uid 10001 --gid moana --home-dir /var/lib/moana --no-create-home moana
COPY moana-server_*_amd64.deb /tmp/
RUN apt-get update && \
    apt-get install -y --no-install-recommends /tmp/moana-server_*_amd64.deb && \
    rm -rf /var/lib/apt/lists/* /tmp/*.deb
USER 10001:10001
EXPOSE 50051 8080
VOLUME /var/lib/moana
ENTRYPOINT ["/usr/bin/moana-server"]
CMD ["--config", "/etc/moana/site.conf"]

#!/usr/bin/env bash
# Boots a Debian 12 container with systemd as PID 1 (systemd-nspawn), installs
# the moana-server package in it with apt (its dependencies from
# deb.debian.org), enables moana-server.service, boots, and checks from a unit
# inside the container: the unit reaches "active" through Type=notify
# (READY=1) with its STATUS= line, GET /api/v1/health and /metrics answer, it
# runs as moana, moana-client replays a generated sequence through it, a
# SIGKILL is followed by a restart (Restart=on-failure), installing a newer
# version of the package restarts it (postinst: try-restart) and the stream's
# points are still there, a second site runs as moana-server@garden.service,
# and removing the package stops both (prerm) with a graceful exit. The container then powers itself off; the report is printed
# from its root.
#
# Needs root, the network (debootstrap and apt) and a few minutes: not a ctest.
#   apt-get install systemd-container debootstrap
#   deploy/check-packaging.sh build-packaging          # makes the .deb
#   deploy/nspawn-boot-check.sh build-packaging/moana-server_0.1.0_amd64.deb [ROOT_DIR]
# ROOT_DIR (default /var/tmp/moana-nspawn/root) is made by debootstrap once
# and reused; each run installs the package afresh in an overlay of it.
# --register=no --keep-unit: the host need not run systemd itself (without
# them nspawn asks the host's systemd, over the system bus, for a scope and
# machined for a registration: "Failed to open system bus").
set -euo pipefail
deb=$(realpath "${1:?usage: nspawn-boot-check.sh PACKAGE.deb [ROOT_DIR]}")
base=$(realpath -m "${2:-/var/tmp/moana-nspawn/root}")
mirror=${MOANA_DEBIAN_MIRROR:-http://deb.debian.org/debian}
say() { echo "== nspawn-boot-check: $*"; }
fail() { echo "nspawn-boot-check: FAIL: $*" >&2; exit 1; }
[[ $(id -u) -eq 0 ]] || fail "run as root"
for tool in systemd-nspawn debootstrap; do
  command -v $tool > /dev/null || fail "no $tool (apt-get install systemd-container debootstrap)"
done

if [[ ! -x $base/usr/bin/apt-get ]]; then
  say "debootstrap bookworm into $base"
  debootstrap --variant=minbase \
    --include=systemd,systemd-sysv,dbus,adduser,sqlite3,curl,ca-certificates \
    bookworm "$base" "$mirror"
fi

# This run's root: the base below an overlay (the base stays clean).
run=$base.run   # this run's overlay, beside the base
umount "$run/root" 2> /dev/null || true
rm -rf "$run"
mkdir -p "$run/upper" "$run/work" "$run/root"
mount -t overlay overlay -o "lowerdir=$base,upperdir=$run/upper,workdir=$run/work" "$run/root"
trap 'umount "$run/root" 2> /dev/null || true' EXIT
root=$run/root
mkdir -p "$root/debs"
cp "$deb" "$root/debs/"
# The upgrade: the same package as version+1 (as check-packaging.sh does).
version=$(dpkg-deb -f "$deb" Version)
dpkg-deb -R "$deb" "$run/repack"
sed -i "s/^Version: .*/Version: ${version}+nspawn1/" "$run/repack/DEBIAN/control"
dpkg-deb -b "$run/repack" "$root/debs/upgrade.deb" > /dev/null

say "apt-get install ./$(basename "$deb") in the container (not booted)"
systemd-nspawn --quiet --register=no --keep-unit -D "$root" --pipe \
  bash -c "apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends /debs/$(basename "$deb")" \
  > "$run/apt.log" 2>&1 || { tail -n 30 "$run/apt.log"; fail "apt-get install in the container"; }

# The checks, run by systemd inside the booted container.
cat > "$root/usr/local/sbin/moana-check" << 'EOF'
#!/bin/bash
# Runs inside the container (moana-check.service): checks moana-server.service.
exec > /var/log/moana-check.txt 2>&1
ok=1
check() { if eval "$1"; then echo "ok: $2"; else echo "FAILED: $2"; ok=0; fi; }
for _ in $(seq 1 100); do
  [[ $(systemctl is-active moana-server) == active ]] && break
  sleep 0.2
done
systemctl status --no-pager moana-server | head -n 12
check '[[ $(systemctl is-active moana-server) == active ]]' "moana-server.service is active (Type=notify: READY=1)"
check '[[ $(systemctl show -P StatusText moana-server) == "serving on port"* ]]' \
  "STATUS= $(systemctl show -P StatusText moana-server)"
health=$(curl -sf http://127.0.0.1:8080/api/v1/health || true)
check '[[ $health == *writer_ok*true* ]]' "GET /api/v1/health: $health"
check 'curl -sf http://127.0.0.1:8080/metrics | grep -q "^moana_frames_total 0"' "GET /metrics: moana_frames_total 0"
pid=$(systemctl show -P MainPID moana-server)
check '[[ $(stat -c %U /var/lib/moana) == moana && $(stat -c %U /proc/$pid) == moana ]]' \
  "runs as moana, /var/lib/moana owned by moana"
moana synth /tmp/seq --preset ci --frames 30 --quiet > /dev/null
check 'moana-client replay /tmp/seq --server 127.0.0.1:50051 --stream-id cam1 --quiet -o /tmp/r.txt' \
  "moana-client replay of 30 frames"
check 'curl -sf http://127.0.0.1:8080/metrics | grep -qx "moana_frames_total 30"' "/metrics: moana_frames_total 30"
points() {
  moana-client query --server 127.0.0.1:50051 --stream cam1 --format csv -o /tmp/q.csv > /dev/null 2>&1
  echo $(($(wc -l < /tmp/q.csv) - 1))
}
before=$(points)
systemctl kill -s KILL moana-server
for _ in $(seq 1 100); do
  new=$(systemctl show -P MainPID moana-server)
  [[ $new != 0 && $new != "$pid" && $(systemctl is-active moana-server) == active ]] && break
  sleep 0.2
done
check '[[ $new != 0 && $new != "$pid" ]]' "SIGKILL of $pid: restarted as $new (Restart=on-failure; NRestarts=$(systemctl show -P NRestarts moana-server))"
pid=$new
dpkg -i /debs/upgrade.deb > /tmp/upgrade.log 2>&1
new=$(systemctl show -P MainPID moana-server)
check '[[ $(dpkg-query -W -f="\${Version}" moana-server) == *+nspawn1 && $new != "$pid" && $(systemctl is-active moana-server) == active ]]' \
  "upgrade to $(dpkg-query -W -f='${Version}' moana-server): restarted ($pid -> $new)"
for _ in $(seq 1 50); do curl -sf http://127.0.0.1:8080/api/v1/health > /dev/null && break; sleep 0.2; done
after=$(points)
check '[[ $before -gt 0 && $after == "$before" ]]' "the stream's $before points survive the restarts ($after after)"
# A second site on the host: moana-server@garden.service, its own config and ports.
sed 's/^listen = .*/listen = 127.0.0.1:50052/; s/^http_listen = .*/http_listen = 127.0.0.1:8081/;
     s/^metrics_port = .*/metrics_port = 9465/; s/^site = .*/site = garden/' \
  /etc/moana/site.conf > /etc/moana/garden.conf
chgrp moana /etc/moana/garden.conf && chmod 0640 /etc/moana/garden.conf
systemctl start moana-server@garden
check '[[ $(systemctl is-active moana-server@garden) == active && -f /var/lib/moana/garden/moana.db ]] &&
  curl -sf http://127.0.0.1:8081/api/v1/health > /dev/null' \
  "moana-server@garden.service: active, /var/lib/moana/garden/moana.db, health on 8081"
dpkg -r moana-server > /tmp/remove.log 2>&1
check '[[ $(systemctl is-active moana-server) != active && $(systemctl show -P Result moana-server) == success ]]' \
  "dpkg -r: moana-server stopped (prerm), Result=$(systemctl show -P Result moana-server)"
check '[[ $(systemctl is-active moana-server@garden) != active && $(systemctl show -P Result moana-server@garden) == success ]]' \
  "dpkg -r: moana-server@garden stopped (prerm), Result=$(systemctl show -P Result moana-server@garden)"
journalctl -u moana-server --no-pager | tail -n 15
[[ $ok == 1 ]] && echo "ALL OK" || echo "SOME FAILED"
systemctl poweroff
EOF
chmod 755 "$root/usr/local/sbin/moana-check"
cat > "$root/etc/systemd/system/moana-check.service" << 'EOF'
[Unit]
Description=Check moana-server.service, then power off
After=moana-server.service
Wants=moana-server.service
[Service]
Type=oneshot
ExecStart=/usr/local/sbin/moana-check
[Install]
WantedBy=multi-user.target
EOF
systemd-nspawn --quiet --register=no --keep-unit -D "$root" --pipe \
  systemctl enable moana-server.service moana-check.service > /dev/null 2>&1 || fail "systemctl enable"

say "boot (systemd-nspawn --boot; the container powers off after the checks)"
timeout 300 systemd-nspawn --register=no --keep-unit -D "$root" --boot --console=pipe \
  > "$run/boot.log" 2>&1 || echo "systemd-nspawn --boot exited with $?"
[[ -f $root/var/log/moana-check.txt ]] || { tail -n 40 "$run/boot.log"; fail "the container wrote no report (boot log above)"; }
cat "$root/var/log/moana-check.txt"
grep -qx "ALL OK" "$root/var/log/moana-check.txt" || fail "checks in the container (above; boot log $run/boot.log)"
say "ok"

#!/usr/bin/env bash
# Checks the packaging of the service, offline: builds the Debian package
# (CPack DEB), inspects it (control fields, dpkg-shlibdeps Depends, conffiles,
# maintainer scripts, file list), runs lintian on it (fails on any error or
# warning tag; the overrides are deploy/debian/lintian-overrides), runs the packaged tools' --version, verifies
# the systemd units (systemd-analyze verify against a scratch root), installs
# and upgrades the package for real in a throw-away overlay of / when run as
# root with mount namespaces, and renders and checks every kustomize overlay
# when kubectl is there.
# Usage: deploy/check-packaging.sh [BUILD_DIR]   (default: build-packaging)
# A fresh BUILD_DIR builds only the three tools (no tests, no benchmarks).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(realpath -m "${1:-$root/build-packaging}")
jobs=${JOBS:-$(nproc 2>/dev/null || echo 2)}
work=$build/check-packaging
say() { echo "== check-packaging: $*"; }
fail() { echo "check-packaging: FAIL: $*" >&2; exit 1; }

extra=()
if [[ ! -f $build/CMakeCache.txt ]]; then
  extra=(-DMOANA_BUILD_TESTS=OFF -DMOANA_BUILD_BENCHMARKS=OFF)
fi
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr \
  "${extra[@]}" > /dev/null
cmake --build "$build" -j"$jobs" --target moana-server moana-client moana
version=$(sed -n 's/^#define MOANA_VERSION "\(.*\)"/\1/p' "$build/generated/moana/version.h")
[[ -n $version ]] || fail "no MOANA_VERSION in the generated version header"

say "cpack -G DEB (version $version)"
rm -f "$build"/moana-server_*.deb
(cd "$build" && cpack -G DEB > "$build/cpack.log") || { cat "$build/cpack.log"; fail "cpack"; }
deb=$build/moana-server_${version}_amd64.deb
[[ -f $deb ]] || fail "cpack made no $deb: $(ls "$build"/*.deb 2>/dev/null)"

say "dpkg-deb -I $(basename "$deb")"
info=$(dpkg-deb -I "$deb")
echo "$info" | grep -E '^ (Package|Version|Architecture|Depends|Installed-Size):'
field() { dpkg-deb -f "$deb" "$1"; }
[[ $(field Package) == moana-server && $(field Version) == "$version" ]] || fail "Package/Version"
depends=$(field Depends)
for lib in libgrpc++ libprotobuf libsqlite3 libopencv-imgcodecs libabsl adduser sqlite3; do
  [[ $depends == *"$lib"* ]] || fail "Depends lacks $lib (dpkg-shlibdeps?): $depends"
done
control=$work/control
rm -rf "$work" && mkdir -p "$control"
dpkg-deb -e "$deb" "$control"
[[ $(cat "$control/conffiles") == /etc/moana/site.conf ]] || fail "conffiles: $(cat "$control/conffiles")"
for s in postinst prerm postrm; do
  [[ -x $control/$s ]] || fail "no executable $s"
  sh -n "$control/$s" || fail "$s: syntax"
done

say "dpkg-deb -c"
dpkg-deb -c "$deb" | awk '{print $1, $2, $6}' | tee "$work/contents.txt" | grep -v '/$' || true
for f in ./usr/bin/moana-server ./usr/bin/moana-client ./usr/bin/moana ./usr/bin/moana-backup \
    ./usr/lib/systemd/system/moana-server.service ./usr/lib/systemd/system/moana-server@.service \
    ./etc/moana/site.conf ./usr/share/doc/moana-server/README.md \
    ./usr/share/doc/moana-server/BENCHMARKS.md \
    ./usr/share/doc/moana-server/copyright ./usr/share/doc/moana-server/changelog.gz \
    ./usr/share/doc/moana-server/examples/prometheus/moana-rules.yml \
    ./usr/share/man/man1/moana-server.1.gz ./usr/share/man/man1/moana-client.1.gz \
    ./usr/share/man/man1/moana.1.gz ./usr/share/man/man1/moana-backup.1.gz \
    ./usr/share/doc/moana-server/examples/site.example.conf; do
  grep -q " $f\$" "$work/contents.txt" || fail "the package lacks $f"
done
grep -qx -- '-rw-r----- root/root ./etc/moana/site.conf' "$work/contents.txt" ||
  fail "site.conf is not 0640 root:root in the package"

tree=$work/root
dpkg-deb -x "$deb" "$tree"
# The newest changelog entry is this version (bump both together).
top=$(zcat "$tree/usr/share/doc/moana-server/changelog.gz" | sed -n '1s/^moana-server (\([^)]*\)).*/\1/p')
[[ $top == "$version" ]] || fail "deploy/debian/changelog's newest entry is '$top', the package $version"

say "lintian"
if command -v lintian > /dev/null; then
  # Errors and warnings fail; the info tags are printed (README.md "Operating
  # a site" says which are left and why).
  lintian --fail-on error,warning --display-info --tag-display-limit 0 "$deb" \
    > "$work/lintian.txt" 2>&1 || { cat "$work/lintian.txt"; fail "lintian (E: or W: above)"; }
  grep -v '^running with root privileges' "$work/lintian.txt" || true
  echo "lintian: no errors, no warnings ($(grep -c '^I: ' "$work/lintian.txt" || true) info," \
    "$(lintian --show-overrides "$deb" 2> /dev/null | grep -c '^O: ' || true) overridden)"
else
  echo "skipped: no lintian (apt-get install lintian)"
fi

say "the packaged tools' --version"
for tool in moana-server moana-client moana; do
  out=$("$tree/usr/bin/$tool" --version)
  echo "$out"
  [[ $out == "$tool $version" ]] || fail "$tool --version printed '$out'"
done

say "systemd-analyze verify (scratch root: the package's files and the host's units)"
if command -v systemd-analyze > /dev/null; then
  mkdir -p "$tree/etc/moana"
  cp -an /usr/lib/systemd/system/. "$tree/usr/lib/systemd/system/"
  cp "$tree/etc/moana/site.conf" "$tree/etc/moana/lobby.conf"
  verify=$(systemd-analyze verify --root="$tree" moana-server.service moana-server@lobby.service 2>&1) ||
    fail "systemd-analyze verify: $verify"
  [[ -z $verify ]] || fail "systemd-analyze verify printed: $verify"
  echo "systemd-analyze verify: moana-server.service moana-server@lobby.service: clean"
else
  echo "skipped: no systemd-analyze"
fi

say "install, edit, upgrade, remove in an overlay of / (nothing on this host changes)"
# Can this host mount an overlay of / in a private mount namespace? (Not in
# every container: an upper directory on overlayfs, or no CAP_SYS_ADMIN.)
overlay_ok() {
  [[ $(id -u) -eq 0 ]] || return 1
  local probe=$work/ovl-probe
  rm -rf "$probe"
  mkdir -p "$probe/upper" "$probe/work" "$probe/root"
  unshare -m --fork sh -c 'mount -t overlay overlay -o "lowerdir=/,upperdir=$1/upper,workdir=$1/work" "$1/root"' \
    _ "$probe" 2> /dev/null
}
if overlay_ok; then
  # The upgrade: the same package as version+1 (control edited, files kept).
  repack=$work/repack
  dpkg-deb -R "$deb" "$repack"
  sed -i "s/^Version: .*/Version: ${version}+check1/" "$repack/DEBIAN/control"
  dpkg-deb -b "$repack" "$work/upgrade.deb" > /dev/null
  cp "$deb" "$work/first.deb"
  unshare -m --fork bash -euo pipefail -c '
    work=$1
    mkdir -p "$work/ovl/upper" "$work/ovl/work" "$work/ovl/root"
    mount -t overlay overlay -o "lowerdir=/,upperdir=$work/ovl/upper,workdir=$work/ovl/work" "$work/ovl/root"
    r=$work/ovl/root
    mount --rbind /dev "$r/dev"; mount -t proc proc "$r/proc"
    mkdir -p "$r/debs"; mount --bind "$work" "$r/debs"
    inroot() { chroot "$r" "$@"; }
    inroot dpkg -i /debs/first.deb > /dev/null
    inroot getent passwd moana > /dev/null
    inroot stat -c "%U:%G %a %n" /etc/moana/site.conf /var/lib/moana
    [[ $(inroot stat -c %G:%a /etc/moana/site.conf) == moana:640 ]]
    [[ $(inroot stat -c %U:%a /var/lib/moana) == moana:750 ]]
    # What a site has made by the time of the upgrade: an edited config, a database.
    echo "site = edited" >> "$r/etc/moana/site.conf"
    inroot sqlite3 /var/lib/moana/lobby.db "CREATE TABLE t(x); INSERT INTO t VALUES (42)"
    inroot dpkg -i --force-confold /debs/upgrade.deb > /dev/null
    [[ $(inroot dpkg-query -W -f="\${Version}" moana-server) == *+check1 ]]
    grep -q "^site = edited" "$r/etc/moana/site.conf"
    [[ $(inroot sqlite3 /var/lib/moana/lobby.db "SELECT x FROM t") == 42 ]]
    echo "upgrade kept the edited /etc/moana/site.conf and /var/lib/moana/lobby.db"
    inroot dpkg --purge moana-server > /dev/null 2>&1
    [[ -f $r/var/lib/moana/lobby.db && ! -e $r/usr/bin/moana-server ]]
    echo "purge removed the binaries and kept /var/lib/moana"
  ' _ "$work" || fail "install/upgrade in the overlay"
  rm -rf "$work/ovl"
else
  echo "skipped: needs root, mount namespaces (unshare -m) and an overlay of / (this host refuses one)"
fi

say "kustomize overlays"
if command -v kubectl > /dev/null; then
  for overlay in "$root"/deploy/k8s/overlays/*/; do
    site=$(basename "$overlay")
    kubectl kustomize "$overlay" > "$work/k8s-$site.yaml" || fail "kubectl kustomize $site"
    if python3 -c 'import yaml' 2> /dev/null; then
      python3 "$root/deploy/k8s/check_manifests.py" < "$work/k8s-$site.yaml" || fail "manifests of $site"
    else
      echo "$site: rendered ($(grep -c '^kind:' "$work/k8s-$site.yaml") objects); no python3-yaml: not checked"
    fi
  done
else
  echo "skipped: no kubectl (not a Debian 12 package)"
fi
say "ok: $deb"

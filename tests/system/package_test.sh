#!/usr/bin/env bash
# Builds the Debian package from a built tree (cpack -G DEB), unpacks it and checks what it
# installs. Usage: package_test.sh BUILD_DIR
set -euo pipefail
build=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
(cd "$build" && cpack -G DEB -B "$work/out" >"$work/cpack.log" 2>&1) || { cat "$work/cpack.log"; exit 1; }
deb=$(ls "$work"/out/*.deb)
info=$(dpkg-deb --info "$deb")  # (not piped into grep -q: SIGPIPE would fail the pipeline)
case "$info" in *"Package: handeye"*) ;; *) echo "FAIL: package name"; exit 1 ;; esac
dpkg-deb -x "$deb" "$work/root"
dpkg-deb -e "$deb" "$work/control"
fail=0
for f in usr/sbin/handeyed usr/bin/handeyectl usr/bin/handeye-sim \
         usr/lib/systemd/system/handeyed.service usr/lib/systemd/system/handeye-verify.service \
         usr/lib/systemd/system/handeye-verify.timer usr/lib/sysusers.d/handeye.conf usr/lib/tmpfiles.d/handeye.conf \
         etc/handeye/handeyed.toml usr/share/handeye/presets/generic.toml usr/share/handeye/presets/ur.toml \
         usr/share/handeye/presets/kinova_gen3.toml usr/share/doc/handeye/daemon.md; do
  if [ ! -e "$work/root/$f" ]; then echo "FAIL: /$f is not in the package"; fail=1; fi
done
grep -qx /etc/handeye/handeyed.toml "$work/control/conffiles" || { echo "FAIL: the configuration is not a conffile"; fail=1; }
# The unit starts the binary the package installs; the packaged binaries run.
grep -q "^ExecStart=/usr/sbin/handeyed " "$work/root/usr/lib/systemd/system/handeyed.service" || { echo "FAIL: ExecStart"; fail=1; }
grep -q "^ExecStart=/usr/bin/handeyectl verify" "$work/root/usr/lib/systemd/system/handeye-verify.service" || { echo "FAIL: the check's ExecStart"; fail=1; }
# Shipped disabled: no maintainer script enables the timer.
if ls "$work/control" | grep -q -E '^(postinst|preinst)$' && grep -q "handeye-verify" "$work"/control/p*inst; then
  echo "FAIL: a maintainer script enables the timer"; fail=1
fi
"$work/root/usr/bin/handeyectl" --help >/dev/null || { echo "FAIL: handeyectl --help"; fail=1; }
"$work/root/usr/sbin/handeyed" --check-config --config "$work/root/etc/handeye/handeyed.toml" >/dev/null ||
  { echo "FAIL: the packaged example configuration is not valid"; fail=1; }
if [ $fail -ne 0 ]; then echo "0 passed, 1 failed"; exit 1; fi
echo "package: $(basename "$deb"), $(dpkg-deb -c "$deb" | wc -l) entries"
echo "1 passed, 0 failed"

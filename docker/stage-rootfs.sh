#!/usr/bin/env bash
# Stages the root filesystem of the no-pull image (docker/Dockerfile.local) from
# binaries built on this host: `docker/stage-rootfs.sh [BIN_DIR [BIN...]]` (default
# target/release; default binaries: the three services, plus nav-eval, table-ctl,
# zenoh-router and zenoh-put where they are built). Copies each binary without debug
# info, every shared library `ldd` names (with the dynamic loader), and the files a
# non-root user needs. `docker/bench image` builds what a topology runs and calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
bin_dir=${1:-target/release}
[ $# -gt 0 ] && shift
required=("$@")
optional=()
if [ ${#required[@]} -eq 0 ]; then
  required=(table-sim imu-emu nav-client)
  optional=(nav-eval table-ctl zenoh-router zenoh-put)
fi
stage=target/docker-stage
rm -rf "$stage"
mkdir -p "$stage/usr/local/bin" "$stage/etc" "$stage/tmp" "$stage/reports" "$stage/scenarios"
staged=()
stage_bin() {
  local b=$1
  objcopy --strip-debug "$bin_dir/$b" "$stage/usr/local/bin/$b"
  ldd "$bin_dir/$b" | awk '$2 == "=>" { print $3 } $1 ~ /^\// { print $1 }' | while read -r lib; do
    [ -n "$lib" ] && [ -e "$lib" ] || continue
    mkdir -p "$stage$(dirname "$lib")"
    cp -L "$lib" "$stage$lib"
  done
  staged+=("$b")
}
for b in "${required[@]}"; do
  test -x "$bin_dir/$b" || { echo "stage-rootfs: $bin_dir/$b missing (docker/bench image builds it, or cargo build --release --bin $b)" >&2; exit 1; }
  stage_bin "$b"
done
for b in "${optional[@]}"; do
  if test -x "$bin_dir/$b"; then stage_bin "$b"; fi
done
cp scenarios/*.toml "$stage/scenarios/"
echo "root:x:0:0:root:/:/sbin/nologin" > "$stage/etc/passwd"
echo "sinsbench:x:10001:10001:sinsbench:/reports:/sbin/nologin" >> "$stage/etc/passwd"
printf 'root:x:0:\nsinsbench:x:10001:\n' > "$stage/etc/group"
chmod 1777 "$stage/tmp"
chmod 0777 "$stage/reports"
du -sh "$stage" | awk '{ print "stage-rootfs: " $1 " in '"$stage"' ('"${staged[*]}"')" }'

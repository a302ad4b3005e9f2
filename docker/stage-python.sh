#!/usr/bin/env bash
# Stages the root filesystem of the no-pull image of the Python example navigator
# (docker/Dockerfile.python.local, image sinsbench-python): `docker/stage-python.sh
# PYTHON`, where PYTHON is the interpreter of a virtual environment that holds
# examples/python/requirements.txt and has run examples/python/generate.py. Copies the
# base interpreter at its own path, its standard library (without its tests, IDLE,
# tkinter and its own site-packages), the environment's site-packages to
# /opt/venv/site-packages, the example to /opt/py-sins, and every shared library `ldd`
# names for the interpreter and for each extension module. The tests' own packages
# (rosbags with numpy and ruamel, websockets) stay out: the navigator needs none. `docker/bench image
# --foreign` makes the environment and calls this.
set -euo pipefail
cd "$(dirname "$0")/.."
py=${1:?usage: docker/stage-python.sh PYTHON (a venv interpreter with the example requirements)}
stage=target/docker-stage-python
[ -f examples/python/gen/sinsbench/v1/imu_pb2.py ] || {
  echo "stage-python: examples/python/gen is missing: run $py examples/python/generate.py" >&2; exit 1; }
read -r base ver site exe < <("$py" -c '
import os, site, sys, sysconfig
v = "%d.%d" % sys.version_info[:2]
exe = os.path.join(sys.base_prefix, "bin", "python" + v)
if not os.path.exists(exe):
    exe = os.path.realpath(sys.executable)
print(sys.base_prefix, v, site.getsitepackages()[0], exe)')
stdlib="$base/lib/python$ver"
[ -d "$stdlib" ] || { echo "stage-python: no standard library at $stdlib" >&2; exit 1; }
rm -rf "$stage"
mkdir -p "$stage/usr/local/bin" "$stage/etc" "$stage/tmp" "$stage/opt/venv" "$stage/opt/py-sins"
copy_libs() {
  ldd "$1" 2>/dev/null | awk '$2 == "=>" { print $3 } $1 ~ /^\// { print $1 }' | while read -r lib; do
    [ -n "$lib" ] && [ -e "$lib" ] || continue
    [ -e "$stage$lib" ] && continue
    mkdir -p "$stage$(dirname "$lib")"
    cp -L "$lib" "$stage$lib"
  done
}
mkdir -p "$stage$(dirname "$exe")"
cp -L "$exe" "$stage$exe"
ln -s "$exe" "$stage/usr/local/bin/python3"
copy_libs "$exe"
mkdir -p "$stage$stdlib"
tar -C "$stdlib" --exclude=./site-packages --exclude=./dist-packages --exclude=./test \
  --exclude=./idlelib --exclude=./tkinter --exclude=./turtledemo --exclude=./ensurepip \
  --exclude=./lib2to3 --exclude='./config-*' --exclude=__pycache__ -cf - . | tar -C "$stage$stdlib" -xf -
tar -C "$site" --exclude=__pycache__ --exclude='./pip' --exclude='./pip-*' --exclude='./setuptools*' \
  --exclude='./grpc*' \
  --exclude='./rosbags*' --exclude='./numpy*' --exclude='./ruamel*' --exclude='./websockets*' \
  -cf - . | tar -C "$stage/opt/venv" -xf -
mv "$stage/opt/venv" "$stage/opt/venv-tmp" && mkdir -p "$stage/opt/venv" && mv "$stage/opt/venv-tmp" "$stage/opt/venv/site-packages"
tar -C examples/python --exclude=__pycache__ --exclude=.venv -cf - . | tar -C "$stage/opt/py-sins" -xf -
find "$stage" -name '*.so*' -type f | while read -r so; do copy_libs "$so"; done
echo "root:x:0:0:root:/:/sbin/nologin" > "$stage/etc/passwd"
echo "sinsbench:x:10001:10001:sinsbench:/tmp:/sbin/nologin" >> "$stage/etc/passwd"
printf 'root:x:0:\nsinsbench:x:10001:\n' > "$stage/etc/group"
chmod 1777 "$stage/tmp"
du -sh "$stage" | awk '{ print "stage-python: " $1 " in '"$stage"' (python '"$ver"' from '"$base"')" }'

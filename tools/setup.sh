#!/usr/bin/env bash
# Set up a fresh machine: system libraries (OSMesa/EGL, fonts, Chromium for the
# gallery test) and a virtual environment with every extra. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES="libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 fonts-dejavu-core chromium"
missing=""
for pkg in $APT_PACKAGES; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing="$missing $pkg"
done
if [ -n "$missing" ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing system packages:$missing"
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.kaihara-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip uv
  # uv resolves the extras in seconds; pip backtracks for many minutes between s3fs's
  # aiobotocore (a narrow botocore range) and moto's boto3 (hundreds of releases, each
  # wanting the botocore of its own day). Users' installs (pip) are checked by check_wheel.sh.
  .venv/bin/uv pip install -q --python .venv/bin/python -e '.[render,archive,service,test]'
  # Bytecode ahead of time: every process (each CLI call, Dask and service worker, test
  # subprocess) loads it instead of compiling at start-up.
  .venv/bin/python -m compileall -q -j 0 .venv/lib >/dev/null || true
  touch "$stamp"
fi
.venv/bin/python -m compileall -q -j 0 kaihara_kf tests benchmarks >/dev/null || true  # the checkout: quick

#!/usr/bin/env bash
# One-command set-up on a fresh Debian machine (as root, or with sudo): system libraries for offscreen EGL
# rendering and open3d, a virtual environment in .venv with scenegen and its test extra, then the main job:
# a scene from the built-in demo assets, written to out/scene.h5 (and out/scene.glb).
set -euo pipefail
cd "$(dirname "$0")"
APT_PACKAGES="libegl1 libgl1-mesa-dri libgl1 libusb-1.0-0 libgomp1 chromium"
missing=""
for p in $APT_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
# byte-compiled once here: where PYTHONDONTWRITEBYTECODE is set (CI images, sandboxes) every command would
# otherwise compile the packages' sources again (make-scene's imports: about 0.08 s of its 1 s)
.venv/bin/python -m compileall -q scenegen labels sim render viewer
mkdir -p out
.venv/bin/scenegen make-scene --out out/scene.h5 --export out/scene.glb

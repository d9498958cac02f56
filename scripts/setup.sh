#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its test, RL, Ray and video extras.
# Open3D needs the system library libusb-1.0 (Debian package libusb-1.0-0).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing libusb-1.0-0 (needed by Open3D) with apt-get"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0
  else
    echo "setup: Open3D needs the system library libusb-1.0 (Debian/Ubuntu package 'libusb-1.0-0')." >&2
    echo "setup: run 'sudo apt-get install libusb-1.0-0' (or your distribution's equivalent) and retry." >&2
    exit 1
  fi
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PYTHON"
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch==2.13.0 is pinned in pyproject.toml so pip never pulls a multi-GB CUDA build.
.venv/bin/python -m pip install -q -e ".[dev,rl,ray,video,onnx]"
.venv/bin/python -c "import open3d, ompl, fcl, mujoco, torch; print('setup: ok, torch', torch.__version__)"

#!/usr/bin/env bash
# One-time set-up used by `make demo`, `make test` and `make bench`:
#   1. the Debian libraries the Python packages need (open3d -> libusb-1.0-0; the page test ->
#      chromium + chromium-driver), installed with apt when we are root, otherwise the exact
#      command is printed;
#   2. a virtual environment in .venv with nyud and its dependencies (editable, with dev extras).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

system_packages=(libusb-1.0-0 chromium chromium-driver)
missing=()
for pkg in "${system_packages[@]}"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "setup: installing Debian packages: ${missing[*]}"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq >/dev/null
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    else
        echo "setup: missing Debian packages: ${missing[*]}" >&2
        echo "setup: run: sudo apt-get install -y ${missing[*]}" >&2
        echo "setup: (libusb-1.0-0 is needed by open3d; chromium is only needed by the page test)" >&2
    fi
fi

if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $PYTHON"
    "$PYTHON" -m venv .venv
fi
echo "setup: installing nyud and its dependencies into .venv"
# no `pip install --upgrade pip setuptools wheel` first: Python 3.11's bundled pip (>= 23) builds
# the editable install (PEP 660) in an isolated environment holding the setuptools>=77 + wheel of
# pyproject.toml's [build-system], so upgrading the venv's own copies only costs time
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[dev,cnn]"

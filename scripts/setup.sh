#!/usr/bin/env bash
# One-time set-up used by `make demo`, `make test`, `make bench` and `make lint`:
#   1. the Debian libraries the Python packages need (open3d -> libusb-1.0-0; the page test ->
#      chromium + chromium-driver), installed with apt when we are root, otherwise the exact
#      command is printed;
#   2. a virtual environment in .venv with nyud (editable) and its dependencies: `setup.sh demo`
#      installs what the demo runs (the `cnn` extra included), `setup.sh dev` also the test,
#      benchmark and lint tools of the `dev` extra (only those when the demo set is already
#      there, so `make demo` then `make test` resolves nyud's dependencies once);
#   3. byte-compiles what was installed, in parallel (see below).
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
MODE=${1:-dev}
case "$MODE" in demo|dev) ;; *) echo "usage: scripts/setup.sh [demo|dev]" >&2; exit 2 ;; esac
# no `pip install --upgrade pip setuptools wheel` first: Python 3.11's bundled pip (>= 23) builds
# the editable install (PEP 660) in an isolated environment holding the setuptools>=77 + wheel of
# pyproject.toml's [build-system], so upgrading the venv's own copies only costs time.
# --no-compile: pip byte-compiles every installed file one by one in its own process (about half
# of the set-up's CPU time); step 3 compiles the same files on every core instead.
PIP=(.venv/bin/python -m pip install -q --disable-pip-version-check --no-compile)
base_current() {   # the demo set is installed and nothing it was installed from changed since
    local stamp=.venv/.nyud-installed
    [ -f "$stamp" ] && [ "$stamp" -nt pyproject.toml ] && [ "$stamp" -nt setup.py ] \
        && [ "$stamp" -nt scripts/setup.sh ]
}
if [ "$MODE" = dev ] && base_current; then
    echo "setup: installing the test, benchmark and lint tools (nyud's dev extra) into .venv"
    # the dev extra's requirements, read from pyproject.toml (one list to keep), resolved against
    # what is installed: nyud itself is neither rebuilt nor reinstalled
    mapfile -t dev < <(.venv/bin/python -c 'import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["dev"]))')
    "${PIP[@]}" "${dev[@]}"
else
    extras=cnn
    [ "$MODE" = dev ] && extras=dev,cnn
    echo "setup: installing nyud and its dependencies into .venv (extras: $extras)"
    "${PIP[@]}" -e ".[$extras]"
fi
# 3. Byte-compile in parallel (-j 0: one process per core), as pip would have, with two
#    exceptions: the test suites that third-party packages ship (their tests/ folders, about a
#    fifth of the code, and torch's test helpers) are never imported by nyud, so they are left as
#    source; and nyud's own modules are compiled too, since every demo command imports them (with
#    PYTHONDONTWRITEBYTECODE set, Python would otherwise compile them again in every process).
#    A file that does not compile on this Python (torch ships some for 3.12 only) is skipped,
#    as pip skips it; -qq keeps its message out of the log.
site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
.venv/bin/python -m compileall -qq -j 0 -x 'site-packages/((.*/)?tests|torch/testing/_internal)/' \
    "$site" nyud metrics baselines leaderboard || true

#!/usr/bin/env bash
# `make demo`: the whole nyud pipeline on the embedded synthetic default.
# Each stage is one script in demo/stages/, run in name order with these variables set:
#   NYUD        the nyud command (from .venv)
#   DEMO        the output folder (default demo-output/), wiped at the start (unless NYUD_DEMO_RESUME=1)
#   DATASETS    the dataset store root inside it
set -euo pipefail
cd "$(dirname "$0")/.."
export DEMO="${NYUD_DEMO_DIR:-demo-output}"
mkdir -p "$DEMO"
DEMO="$(cd "$DEMO" && pwd)"
export NYUD="$PWD/.venv/bin/nyud"
export PY="$PWD/.venv/bin/python"
export DATASETS="$DEMO/datasets"
export NYUD_HOME="$DATASETS"
# a fresh demo each time; NYUD_DEMO_RESUME=1 keeps the folder, so `nyud reproduce` skips the
# steps whose inputs are unchanged (content hashes in $DEMO/reproduce-state.json)
if [ -z "${NYUD_DEMO_RESUME:-}" ]; then
    # dataset versions are read-only (0555 folders): make them writable before removing
    chmod -R u+w "${DEMO:?}" 2>/dev/null || true
    rm -rf "${DEMO:?}"/*
else
    rm -f "$DEMO/OUTPUTS.txt"
fi
start=$(date +%s)
for stage in demo/stages/[0-9]*.sh; do
    [ -e "$stage" ] || continue
    echo "== demo stage: $(basename "$stage" .sh)"
    t0=$(date +%s)
    bash -euo pipefail "$stage"
    echo "   ($(( $(date +%s) - t0 )) s)"
done
echo
echo "demo finished in $(( $(date +%s) - start )) s; outputs are in $DEMO"
if [ -f "$DEMO/OUTPUTS.txt" ]; then cat "$DEMO/OUTPUTS.txt"; fi

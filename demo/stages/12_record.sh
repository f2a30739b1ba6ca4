#!/usr/bin/env bash
# Record: replay one synthetic scene through the crash-safe raw-dump recorder (as a Kinect would
# be recorded), then read the recording back with the tolerant dump reader's extraction.
set -euo pipefail
scene=$(ls "$DEMO/synth/scenes" | head -n 1)
$NYUD --quiet record --source "replay:$DEMO/synth/scenes" --scene "$scene" --max-frames 15 \
    -o "$DEMO/recorded/$scene"
$NYUD --quiet extract "$DEMO/recorded" -o "$DEMO/recorded-frames" --select every:0.25 --workers 1
n=$(grep -c '' "$DEMO/recorded/$scene/INDEX.txt")
echo "   recorded $n files of $scene; extracted: $(find "$DEMO/recorded-frames" -name '*.npz' | wc -l) frames"
echo "recorded dump (replayed through nyud record): $DEMO/recorded/$scene" >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 10 (synth): the synthetic NYU-style capture set every later stage works on (budget 120 s).
set -euo pipefail
rm -rf "$DEMO/synth"
$NYUD --quiet synth --preset demo --seed 0 -o "$DEMO/synth"
{
  echo "synth: $DEMO/synth/scenes.json (preset demo: 12 scenes with the NYU V2 scene-type mix, raw dumps in $DEMO/synth/scenes)"
  echo "synth: $DEMO/synth/labelme (LabelMe XML + JPEG of the labelled frames)"
  echo "synth: $DEMO/synth/support (support annotations)"
  echo "synth: $DEMO/synth/calibration (checkerboard sequences, truth.json)"
  echo "synth: $DEMO/synth/truth (exact ground truth)"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Calibrate the synthetic Kinect from its checkerboard sequences; print the errors vs truth.json.
set -euo pipefail
$NYUD --quiet calibrate "$DEMO/synth/calibration" -o "$DEMO/camera.json" \
    --report "$DEMO/calibration-report.json"
echo "camera parameters (calibrated): $DEMO/camera.json" >> "$DEMO/OUTPUTS.txt"
echo "calibration fit and errors vs truth: $DEMO/calibration-report.json" >> "$DEMO/OUTPUTS.txt"

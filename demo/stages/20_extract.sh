#!/usr/bin/env bash
# Extract the labelled frames: sync, select (frames with a LabelMe file), register, write.
# Registration uses the default camera (the NYU V2 calibration, which the synthetic rig uses),
# so the frames line up with the synthetic ground truth; $DEMO/camera.json is the estimate.
set -euo pipefail
$NYUD --quiet extract "$DEMO/synth/scenes" -o "$DEMO/frames" \
    --select "labelled:$DEMO/synth/labelme" --workers 2
$PY - "$DEMO/frames/extract-report.json" <<'PY'
import json, sys
t = json.load(open(sys.argv[1]))["totals"]
print(f"   extracted {t['written']} frames from {t['scenes']} scenes "
      f"({t['failed']} failed; dump problems: {t['dump_problems'] or 'none'})")
PY
echo "registered frames: $DEMO/frames (report: $DEMO/frames/extract-report.json)" >> "$DEMO/OUTPUTS.txt"

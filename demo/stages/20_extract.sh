#!/usr/bin/env bash
# Extract (run by `nyud reproduce` in stage 10): sync, select the frames that have a LabelMe
# file, register, write. Registration uses the default camera (the NYU V2 calibration, which the
# synthetic rig uses), so the frames line up with the synthetic ground truth; $DEMO/camera.json
# is the estimate. This stage prints what the extraction did.
set -euo pipefail
$PY - "$DEMO/frames/extract-report.json" <<'PY'
import json, sys
t = json.load(open(sys.argv[1]))["totals"]
print(f"   extracted {t['written']} frames from {t['scenes']} scenes "
      f"({t['failed']} failed; dump problems: {t['dump_problems'] or 'none'})")
PY
echo "registered frames: $DEMO/frames (report: $DEMO/frames/extract-report.json)" >> "$DEMO/OUTPUTS.txt"

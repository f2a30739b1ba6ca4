#!/usr/bin/env bash
# Stage 47 (extents): the support-extent ground truth that `nyud synth` writes (thesis section
# 8.5, Fig. 8.5(b); docs/extent.md) becomes the minor version synthetic@1.1.0 (same frames,
# annotations and splits as 1.0.0 + the extent masks), and the no-completion baseline
# extent-visible-planes is trained, run and scored against it with the boundary-band error
# (section 8.5.1), through `nyud baseline` and `nyud score`.
set -euo pipefail
FRAMES="$DEMO/frames-filled"
[ -d "$FRAMES" ] || FRAMES="$DEMO/frames"   # as stage 40 did
EXTENTS="$DEMO/synth/extents"
RESULTS="$DEMO/results"
mkdir -p "$RESULTS" "$DEMO/models" "$DEMO/submissions" "$DEMO/figures"

"$NYUD" --quiet build --frames "$FRAMES" --annotations "$DEMO/annotations" \
    --name synthetic --version 1.1.0 --parent 1.0.0 --splits "$DEMO/split-config.json" \
    --extents "$EXTENTS" | tee "$DEMO/build-extents.txt"

method=extent-visible-planes
"$NYUD" --quiet baseline fit "$method" --dataset synthetic@1.1.0 -o "$DEMO/models/$method.zip"
"$NYUD" --quiet baseline predict "$method" --model "$DEMO/models/$method.zip" \
    --dataset synthetic@1.1.0 --split test -o "$DEMO/submissions/$method"
"$NYUD" --quiet score "$DEMO/submissions/$method" --split test -o "$RESULTS/$method.json" \
    --record --db "$DEMO/leaderboard.sqlite" | tee "$RESULTS/$method.txt"

# one test frame: true extent (red), prediction (green) over the RGB image; yellow = both
$PY - synthetic 1.1.0 "$DEMO/submissions/$method" "$DEMO/figures" <<'PY'
import os, sys
from pathlib import Path
import cv2
import numpy as np
from nyud.store import DatasetStore

name, version, sub, figures = sys.argv[1], sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
with DatasetStore(os.environ["NYUD_HOME"]).open(name, version) as ds:
    fid = ds.split("test")[0]
    truth, rgb = ds.read_extent(fid), ds.read_frame(fid).rgb
    pred = cv2.imread(str(sub / f"{fid}.png"), cv2.IMREAD_UNCHANGED) > 0
    overlay = rgb[:, :, ::-1].astype(np.float32) * 0.5
    overlay[..., 2] += 110 * truth
    overlay[..., 1] += 110 * pred
    path = figures / f"extent-{fid.partition('/')[0]}.png"
    cv2.imwrite(str(path), np.clip(overlay, 0, 255).astype(np.uint8))
    print(f"   figure: {path}")
PY
{
  echo "extents: $EXTENTS (support-extent truth of the labelled frames; docs/extent.md)"
  echo "extents: $DEMO/build-extents.txt (synthetic@1.1.0 = 1.0.0 + extent ground truth, a minor version)"
  echo "extents: $RESULTS/$method.json (boundary-band error, recorded in $DEMO/leaderboard.sqlite); figure $DEMO/figures/extent-*.png"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 47 (extents): support-extent ground truth (thesis section 8.5, Fig. 8.5(b)) for the
# labelled frames, stored as the minor version synthetic@1.1.0 (same frames, annotations and
# splits as 1.0.0 + the extent masks), and an honest no-completion baseline scored against it
# with the boundary-band error (section 8.5.1). Budget ~30 s. See docs/extent.md.
set -euo pipefail
FRAMES="$DEMO/frames-filled"
[ -d "$FRAMES" ] || FRAMES="$DEMO/frames"   # as stage 40 did
EXTENTS="$DEMO/synth/extents"
SUB="$DEMO/submissions/extent-visible-only"
RESULTS="$DEMO/results"
mkdir -p "$RESULTS" "$DEMO/figures"

# 1. true support extents from the generator's truth (a post-pass over the synth output)
$PY - "$DEMO/synth" <<'PY'
import sys
from nyud.synth.extent import write_extents
print(f"   extents: {write_extents(sys.argv[1])} labelled frames -> {sys.argv[1]}/extents")
PY

# 2. the same inputs as 1.0.0 plus the extents: a minor version (new ground truth)
"$NYUD" --quiet build --frames "$FRAMES" --annotations "$DEMO/annotations" \
    --name synthetic --version 1.1.0 --parent 1.0.0 --splits "$DEMO/split-config.json" \
    --extents "$EXTENTS" | tee "$DEMO/build-extents.txt"

# 3. baseline "extent-visible-only": the pixels the annotation labels as floor or a support
#    class (nyud.synth.extent.SUPPORT_CLASSES); nothing is extended behind occluders
$PY - synthetic 1.1.0 "$SUB" "$DEMO/figures" <<'PY'
import json, os, sys
from pathlib import Path
import cv2
import numpy as np
from nyud.store import DatasetStore
from nyud.synth.extent import SUPPORT_CLASSES, visible_support_extent

name, version, sub, figures = sys.argv[1], sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
with DatasetStore(os.environ["NYUD_HOME"]).open(name, version) as ds:
    test = ds.splits["default"]["test"]
    for fid in test:
        ann = ds.read_annotation(fid)
        pred = visible_support_extent(ann.labels, ann.names)
        (sub / fid).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(sub / f"{fid}.png"), pred.astype(np.uint16))
    (sub / "manifest.json").write_text(json.dumps({
        "method": "extent-visible-only", "task": "extent", "dataset": f"{name}@{version}",
        "split": "test", "split_set": "default",
        "config": {"prediction": "annotation labels in support classes, no completion",
                   "support_classes": sorted(SUPPORT_CLASSES)}}, indent=1))
    # one test frame: truth (red), prediction (green) over the RGB image; yellow = both
    fid = test[0]
    truth, rgb = ds.read_extent(fid), ds.read_frame(fid).rgb
    pred = visible_support_extent(ds.read_annotation(fid).labels, ds.names)
    overlay = rgb[:, :, ::-1].astype(np.float32) * 0.5
    overlay[..., 2] += 110 * truth
    overlay[..., 1] += 110 * pred
    path = figures / f"extent-{fid.partition('/')[0]}.png"
    cv2.imwrite(str(path), np.clip(overlay, 0, 255).astype(np.uint8))
    print(f"   submission: {len(test)} test frames; figure {path}")
PY
"$NYUD" --quiet score "$SUB" --split test -o "$RESULTS/extent-visible-only.json" \
    --record --db "$DEMO/leaderboard.sqlite" | tee "$RESULTS/extent-visible-only.txt"
{
  echo "extents: $EXTENTS (support-extent truth of the labelled frames; docs/extent.md)"
  echo "extents: $DEMO/build-extents.txt (synthetic@1.1.0 = 1.0.0 + extent ground truth, minor)"
  echo "extents: $RESULTS/extent-visible-only.json (boundary-band error of the visible-only baseline, recorded in $DEMO/leaderboard.sqlite); figure $DEMO/figures/extent-*.png"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 25 (registration): the depth holes of the registered frames were filled of the registered frames with the colorization
# method by `nyud reproduce` (what the NYU labelled set's `depths` are); draw one frame: RGB, measured
# (registered) depth, and the filled depth of both methods, with their error inside the holes
# against the synthetic truth. Budget 60 s.
set -euo pipefail
# (the filling itself was run by `nyud reproduce` in stage 10)
mkdir -p "$DEMO/figures"
FIG="$("$PY" - "$DEMO" <<'PY'
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nyud.capture import frames as frames_io
from nyud.capture.fill import fill_depth
from nyud.capture.registration import VALID_REGION

demo = Path(sys.argv[1])
report = json.loads((demo / "frames-filled" / "fill-report.json").read_text())
print(f"   filled {report['totals']['filled']} frames in {report['totals']['seconds']} s", file=sys.stderr)
ids = frames_io.list_frame_ids(demo / "frames-filled")
# the frame with the most missing depth inside the valid region shows the most filling
def missing(fid):
    meta = frames_io.read_frame_meta(demo / "frames-filled", fid)
    return meta["fill"]["holes"]
frame_id = max(ids, key=missing)
frame = frames_io.read_extracted_frame(demo / "frames-filled", frame_id)
cross_bf = fill_depth(frame.rgb, frame.depth, method="cross-bf").depth
truth_file = demo / "synth" / "truth" / f"{frame_id}.npz"
truth = np.load(truth_file)["depth"] if truth_file.is_file() else None
region = np.zeros(frame.depth.shape, bool)
region[VALID_REGION] = True
holes = ~np.isfinite(frame.depth) & region
if truth is not None:
    holes &= np.isfinite(truth)

def caption(name, filled):
    if truth is None:
        return name
    err = (filled - truth)[holes]
    return f"{name}\nRMSE in holes {np.sqrt(np.mean(err ** 2)):.3f} m, abs rel {np.mean(np.abs(err) / truth[holes]):.3f}"

vmax = float(np.nanpercentile(frame.filled_depth, 99.5))
fig, axes = plt.subplots(1, 4, figsize=(17, 3.9), constrained_layout=True)
panels = [("RGB (undistorted)", frame.rgb),
          (f"registered depth ({100 * holes.mean() / region.mean():.1f} % missing in valid region)", frame.depth),
          (caption("colorization (nyud fill)", frame.filled_depth), frame.filled_depth),
          (caption("cross-bilateral", cross_bf), cross_bf)]
for ax, (title, image) in zip(axes, panels):
    if image.ndim == 3:
        ax.imshow(image)
    else:
        shown = ax.imshow(np.ma.masked_invalid(image), cmap="viridis", vmin=0, vmax=vmax)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()
fig.colorbar(shown, ax=axes, shrink=0.8, label="depth (m)")
fig.suptitle(f"depth filling, frame {frame_id}", fontsize=10)
out = demo / "figures" / f"fill-{frame_id.replace('/', '_')}.png"
fig.savefig(out, dpi=80)
print(out)
PY
)"
{
  echo "filled frames (colorization): $DEMO/frames-filled (report: $DEMO/frames-filled/fill-report.json)"
  echo "figure RGB / raw depth / filled depth per method: $FIG"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 54 (segmentation trees, thesis chapter 5, sections 5.1-5.4 and 5.9.1-5.9.2) on synthetic@1.0.0.
# REDUCED PROTOCOL (budget ~2 min on 2 cores): RGB-D only, the boundary classifier and the five
# greedy stages trained on the first 4 training frames (the UCM levels are chosen on those frames
# too, never on test); every test frame is predicted and scored. Two frame workers (dask): the
# training and test frames' geometry and cues, then the test predictions; the three scorings run
# side by side. Measured on a loaded machine (load ~25 on 2 cores): 124 CPU s (112 user + 12 sys)
# for the whole stage, peak RSS 1.0 GB; not yet measured idle (the budget is 60 s wall).
# The full protocol (all training frames, RGB / depth / RGB-D) is
#   nyud baseline fit proposals-greedy-tree --dataset D@V -o M.zip   (and the other chapter-5 methods)
#   python -m nyud.baselines.segmentation.experiments --dataset D@V -o DIR
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
# two frame workers (training frames' geometry and cues, then every test frame's prediction)
$PY -m nyud.baselines.segmentation.demo --dataset "$DATASET" --train-frames 4 --workers 2 \
    --models "$MODELS" --submissions "$SUBS"
# the three scorings side by side (each is single-threaded; the store takes concurrent writers)
pids=()
for method in proposals-greedy-tree instance-greedy-rgbd proposals-ucm-rgbd; do
    $NYUD --quiet score "$SUBS/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null &
    pids+=("$!")
done
for pid in "${pids[@]}"; do wait "$pid"; done
$PY - "$RESULTS" <<'PY' | tee "$RESULTS/chapter5-demo.md"
import json, sys
from pathlib import Path
r = Path(sys.argv[1])
def get(m):
    return json.loads((r / f"{m}.json").read_text())["metrics"]
print("Chapter 5 on the demo data (REDUCED protocol: RGB-D, 4 training frames, UCM levels chosen on them); "
      "thesis numbers are NYU v2, reported in the thesis")
print()
print("| method | weighted CUB | regions / image | reported in the thesis |")
print("|---|---|---|---|")
for m, thesis in (("proposals-greedy-tree", "64.1 / 210.0 ± 106.0"), ("proposals-ucm-rgbd", "Gupta et al.: 70.2 / 195.8 ± 88.5")):
    x = get(m)
    print(f"| {m} | {100 * x['weighted_cub']:.1f} | {x['num_regions']:.1f} ± {x.get('num_regions_std', float('nan')):.1f} | {thesis} |")
x = get("instance-greedy-rgbd")
print()
print(f"instance-greedy-rgbd (final greedy segmentation): weighted coverage {100 * x['weighted_coverage']:.1f}, "
      f"unweighted {100 * x['unweighted_coverage']:.1f} (reported in the thesis: 61.2 / 47.3)")
PY
{
  echo "segmentation trees: $RESULTS/chapter5-demo.md (reduced protocol), $SUBS/{proposals-greedy-tree,instance-greedy-rgbd,proposals-ucm-rgbd}"
} >> "$DEMO/OUTPUTS.txt"

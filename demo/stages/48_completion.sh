#!/usr/bin/env bash
# Stage 48 (scene completion, thesis chapter 8) — a REDUCED protocol, to fit the demo's budget:
#   1. the synthetic shape benchmark of Figure 8.4 with 1 (not 10) occlusion per prototype and
#      small parameter grids (nyud shapes-benchmark --protocol demo): graph cut 4/8, patch
#      in-painting and the CCRF, each tuned on the training shapes only;
#   2. single-frame scene completion (Table 8.1's task, the `completion` task) and the
#      CCRF-extended support extents (a new row of the `extent` task, beside the visible-planes
#      reference extent-visible-planes) on synthetic@1.0.0 (stage 10's build, with the completion
#      truth) but only on its split set `completion-demo`: one scene (3 frames) trains the plane
#      classifier, two scenes (4 frames) are tested, the other rooms are not used. The five
#      methods that share the plane forest and the per-frame completion (completion-visible,
#      -support-extrusion, -ccrf, -support-scores, extent-ccrf-planes) are fitted once and each
#      test frame is completed once (python -m nyud.baselines.extent.demo: the same artifacts and
#      submissions as `nyud baseline fit/predict` per method); completion-support-scores, a score
#      map, is scored at completion-ccrf's false-positive rate (thesis 8.5.2);
#   3. whole-scene fusion (section 8.1) of ONE scene's depth sweep (every 2nd frame, 4 cm voxels)
#      with its true poses, and the scene boundary / plane extension / volume augmentation of
#      sections 8.3.6-8.4 on it (nyud fuse --augment), with meshes to look at.
# The full protocol is `nyud reproduce --preset benchmark` (docs/extent.md).
set -euo pipefail
DATASET=synthetic@1.0.0
SPLIT_SET=completion-demo
RESULTS="$DEMO/results"
mkdir -p "$RESULTS" "$DEMO/models" "$DEMO/submissions"
echo "   reduced protocol: 1 occlusion per shape prototype (8 + 8 images); completion and extents on $DATASET's split set $SPLIT_SET (1 scene trains, 2 scenes / 4 frames tested)"

# 1. Figure 8.4
"$NYUD" --quiet synth-shapes -o "$DEMO/shapes" --per-shape 1
"$NYUD" --quiet shapes-benchmark "$DEMO/shapes" -o "$RESULTS/figure-8.4" --protocol demo --workers 2 \
    > "$RESULTS/figure-8.4.txt"
sed -n '3,8p' "$RESULTS/figure-8.4/figure-8.4.md"

# 2. completion and extents on synthetic@1.0.0's split set completion-demo
"$PY" -m nyud.baselines.extent.demo --dataset "$DATASET" --split-set "$SPLIT_SET" \
    --models "$DEMO/models" --submissions "$DEMO/submissions" 2>&1 | sed 's/^/   /'
LOG="$DEMO/logs/48"
mkdir -p "$LOG"
quietly() {  # a command's progress lines go to its log; shown only when it fails
    local log="$LOG/$1.log"; shift
    "$@" > "$log" 2>&1 || { cat "$log" >&2; return 1; }
}
quietly fit-extent-visible-planes "$NYUD" --quiet baseline fit extent-visible-planes --dataset "$DATASET" \
    --split-set "$SPLIT_SET" -o "$DEMO/models/extent-visible-planes.zip"
quietly predict-extent-visible-planes "$NYUD" --quiet baseline predict extent-visible-planes \
    --model "$DEMO/models/extent-visible-planes.zip" --dataset "$DATASET" --split-set "$SPLIT_SET" --split test \
    -o "$DEMO/submissions/extent-visible-planes"
for method in completion-visible completion-support-extrusion completion-ccrf completion-support-scores \
              extent-visible-planes extent-ccrf-planes; do
    FPR=()
    if [ "$method" = completion-support-scores ]; then   # compared at completion-ccrf's FPR
        FPR=(--completion-fpr "$($PY -c 'import json, sys; print(repr(json.load(open(sys.argv[1]))["metrics"]["completion_fpr"]))' "$RESULTS/completion-ccrf.json")")
    fi
    "$NYUD" --quiet score "$DEMO/submissions/$method" --split test --split-set "$SPLIT_SET" "${FPR[@]}" \
        -o "$RESULTS/$method.json" --record --db "$DEMO/leaderboard.sqlite" > "$RESULTS/$method.txt" \
        2> "$LOG/score-$method.log" || { cat "$LOG/score-$method.log" >&2; exit 1; }
    $PY - "$RESULTS/$method.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
m = r["metrics"]
if r["task"] == "completion" and "completion_scores_accuracy" in m:   # a score map, at the matched FPR
    print(f"   {r['method']:30s} accuracy {100 * m['completion_scores_accuracy']:.1f} %  "
          f"FPR {100 * m['completion_scores_fpr']:.1f} %  TPR {100 * m['completion_scores_tpr']:.1f} %  "
          f"(threshold {m['completion_scores_threshold']:g}: completion-ccrf's FPR)")
elif r["task"] == "completion":
    print(f"   {r['method']:30s} accuracy {100 * m['completion_accuracy']:.1f} %  "
          f"FPR {100 * m['completion_fpr']:.1f} %  TPR {100 * m['completion_tpr']:.1f} %")
else:
    band = m["boundary_band_error"]
    print(f"   {r['method']:30s} boundary-band error, band 4 px: {100 * band['4']:.1f} %")
PY
done
# 3. one scene fused and augmented
first_scene=$($PY -c 'import json, sys; print(min(s["id"] for s in json.load(open(sys.argv[1]))["scenes"]))' "$DEMO/synth/scenes.json")
"$NYUD" --quiet fuse "$DEMO/synth" "$first_scene" -o "$DEMO/fusion/$first_scene" --voxel 0.04 --every 2 --augment \
    | sed -e 's/^/   /' -e '/^   wrote /d'

{
  echo "completion: $DEMO/fusion/$first_scene/ (nyud fuse: mesh.ply, augmented.ply, report.json; open the .ply files in any mesh viewer)"
  echo "completion: $RESULTS/figure-8.4/ (Figure 8.4 shape benchmark, reduced demo protocol)"
  echo "completion: $RESULTS/completion-*.json, $RESULTS/extent-{visible,ccrf}-planes.json ($DATASET, split set $SPLIT_SET: 1 scene trains, 2 are tested)"
} >> "$DEMO/OUTPUTS.txt"

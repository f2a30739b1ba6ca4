#!/usr/bin/env bash
# Stage 48 (scene completion, thesis chapter 8) — a REDUCED protocol, to fit the demo's budget:
#   1. the synthetic shape benchmark of Figure 8.4 with 1 (not 10) occlusion per prototype and
#      small parameter grids (nyud shapes-benchmark --protocol demo): graph cut 4/8, patch
#      in-painting and the CCRF, each tuned on the training shapes only;
#   2. single-frame scene completion (Table 8.1's task, the `completion` task) and the
#      CCRF-extended support extents (a new row of the `extent` task, beside the visible-planes
#      reference extent-visible-planes, moved here from stage 10) on ONE labelled frame of
#      each of three scenes only (one scene trains the plane classifier, two are tested), with
#      their completion truth;
#   3. whole-scene fusion (section 8.1) of ONE scene's depth sweep (every 2nd frame, 4 cm voxels)
#      with its true poses, and the scene boundary / plane extension / volume augmentation of
#      sections 8.3.6-8.4 on it (nyud fuse --augment), with meshes to look at.
# The full protocol is `nyud reproduce --preset benchmark` (docs/extent.md).
set -euo pipefail
FRAMES="$DEMO/frames-filled"
[ -d "$FRAMES" ] || FRAMES="$DEMO/frames"
RESULTS="$DEMO/results"
mkdir -p "$RESULTS" "$DEMO/models" "$DEMO/submissions"
echo "   reduced protocol: 1 occlusion per shape prototype (8 + 8 images); completion on 1 frame of each of 3 scenes (1 train, 2 test)"

# 1. Figure 8.4
"$NYUD" --quiet synth-shapes -o "$DEMO/shapes" --per-shape 1
"$NYUD" --quiet shapes-benchmark "$DEMO/shapes" -o "$RESULTS/figure-8.4" --protocol demo --workers 2 \
    > "$RESULTS/figure-8.4.txt"
sed -n '3,8p' "$RESULTS/figure-8.4/figure-8.4.md"

# 2. three scenes: their frames, annotations, extents and completion truth
SUB="$DEMO/completion-input"
rm -rf "$SUB"; mkdir -p "$SUB/frames" "$SUB/annotations"
scenes=$(ls -1 "$FRAMES" | grep -v '\.' | head -n 3)
for s in $scenes; do
    stem=$(ls -1 "$FRAMES/$s" | grep '\.npz$' | head -n 1); stem=${stem%.npz}
    mkdir -p "$SUB/frames/$s" "$SUB/annotations/$s"
    cp "$FRAMES/$s/$stem.npz" "$FRAMES/$s/$stem.json" "$SUB/frames/$s/"
    cp "$DEMO/annotations/$s/$stem.npz" "$SUB/annotations/$s/"
done
cp "$FRAMES"/*.json "$SUB/frames/"
cp "$DEMO/annotations"/*.json "$SUB/annotations/"
# stage 10 (nyud reproduce) wrote the completion truth of every labelled frame already
[ -d "$DEMO/synth/completion" ] || "$NYUD" --quiet synth-completion "$DEMO/synth" --scenes $scenes
cat > "$SUB/split.json" <<'JSON'
{"seed": 0, "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.34}]}
JSON
"$NYUD" --quiet build --frames "$SUB/frames" --annotations "$SUB/annotations" --name completion-demo \
    --version 1.0.0 --splits "$SUB/split.json" --extents "$DEMO/synth/extents" \
    --completion "$DEMO/synth/completion" | tee "$DEMO/build-completion.txt"

for method in completion-visible completion-support-extrusion completion-ccrf extent-visible-planes extent-ccrf-planes; do
    "$NYUD" --quiet baseline fit "$method" --dataset completion-demo@1.0.0 -o "$DEMO/models/$method.zip"
    "$NYUD" --quiet baseline predict "$method" --model "$DEMO/models/$method.zip" \
        --dataset completion-demo@1.0.0 --split test -o "$DEMO/submissions/$method"
    "$NYUD" --quiet score "$DEMO/submissions/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > "$RESULTS/$method.txt"
    $PY - "$RESULTS/$method.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
m = r["metrics"]
if r["task"] == "completion":
    print(f"   {r['method']:30s} accuracy {100 * m['completion_accuracy']:.1f} %  "
          f"FPR {100 * m['completion_fpr']:.1f} %  TPR {100 * m['completion_tpr']:.1f} %")
else:
    band = m["boundary_band_error"]
    print(f"   {r['method']:30s} boundary-band error, band 4 px: {100 * band['4']:.1f} %")
PY
done
# 3. one scene fused and augmented
first_scene=$(echo "$scenes" | head -n 1)
"$NYUD" --quiet fuse "$DEMO/synth" "$first_scene" -o "$DEMO/fusion/$first_scene" --voxel 0.04 --every 2 --augment \
    | sed -e 's/^/   /' -e '/^   wrote /d'

{
  echo "completion: $DEMO/fusion/$first_scene/ (nyud fuse: mesh.ply, augmented.ply, report.json; open the .ply files in any mesh viewer)"
  echo "completion: $RESULTS/figure-8.4/ (Figure 8.4 shape benchmark, reduced demo protocol)"
  echo "completion: $RESULTS/completion-*.json, $RESULTS/extent-{visible,ccrf}-planes.json (3 scenes; completion-demo@1.0.0)"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 55 (global tree cutting, thesis chapter 5.5-5.9): Tables 5.4/5.5 methods and Table 5.3
# on synthetic@1.0.0. REDUCED PROTOCOL (about 2 minutes): frames at half resolution, 4 training
# frames, UCM levels 0.2/0.4/0.6/0.8, 6 BCFW passes, slack weight from {1, 10} on validation,
# 3 CNN epochs; the full protocol is `nyud reproduce --preset benchmark` (defaults of the
# methods' configs). The window CNN is a small network trained from scratch on CPU, NOT the
# thesis's ImageNet-pretrained network.
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
REDUCED="work_scale=0.5 max_train_frames=4 ucm_thresholds=0.2,0.4,0.6,0.8 max_passes=6 slack_weights=1,10 cnn_epochs=3 boundary_rounds=20 boundary_pixels=2000"
SETS=""
for kv in $REDUCED; do SETS="$SETS --set $kv"; done
METHODS="${GLOBAL_CUT_METHODS:-instance-global-seg-sift instance-global-seg-cnn instance-global-seg-cnn-hamming}"
echo "global tree cut: REDUCED protocol ($REDUCED); the CNN is trained from scratch, not pretrained"
for method in $METHODS; do
    $NYUD --quiet baseline fit "$method" --dataset "$DATASET" --split-set default $SETS \
        -o "$MODELS/$method.zip"
    $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.zip" --dataset "$DATASET" \
        --split test --diagnostics "$RESULTS/$method.diagnostics.json" -o "$SUBS/$method"
    $NYUD --quiet score "$SUBS/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null
    $PY - "$RESULTS/$method.json" "$RESULTS/$method.diagnostics.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))["metrics"]
d = json.load(open(sys.argv[2]))["frames"]
secs = sorted(f["inference_seconds"] for f in d.values())
print(f"  {json.load(open(sys.argv[1]))['method']}: weighted coverage {100 * r['weighted_coverage']:.1f}, "
      f"semantic class accuracy {100 * r.get('class_accuracy', float('nan')):.1f}; inference median "
      f"{secs[len(secs) // 2]:.3f} s over {len(secs)} test frames (reduced protocol)")
PY
done
$PY -m nyud.baselines.segmentation.region_features_table "$DATASET" -o "$RESULTS/table-5.3.md" \
    --scale 0.5 --cnn-epochs 3 --max-frames 18 \
    --reduced "half-resolution frames, 18 annotated frames, 3 CNN epochs, one random split in thirds"
{
  echo "global tree cut: $RESULTS/instance-global-*.json (Tables 5.4/5.5 rows, recorded in $DEMO/leaderboard.sqlite; reduced protocol)"
  echo "global tree cut: $RESULTS/table-5.3.md (Table 5.3 on ground-truth regions; reduced protocol)"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 55 (global tree cutting, thesis chapter 5.5-5.9): Tables 5.4/5.5 methods and Table 5.3
# on synthetic@1.0.0. REDUCED PROTOCOL (budget 100 s wall on 2 idle cores): frames at half
# resolution, 4 training frames, UCM levels 0.2/0.4/0.6/0.8, 5 BCFW passes, slack weight C = 1
# fixed (no choice on validation), 3 CNN epochs; Table 5.3 on 12 annotated frames. Two jobs, one per core:
# (1) the three SEG-tree methods trained and predicted in ONE process
# (nyud.baselines.segmentation.global_demo: the per-frame geometry, boundary classifier, window
# CNN, trees and features computed once for all three; each model is exactly the one
# `nyud baseline fit NAME --set ...` trains), then scored; (2) Table 5.3. The full protocol is
# `nyud reproduce --preset benchmark` (defaults of the methods' configs). The window CNN is a
# small network trained from scratch on CPU, NOT the thesis's ImageNet-pretrained network.
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
LOGS="$DEMO/logs/55"
mkdir -p "$MODELS" "$SUBS" "$RESULTS" "$LOGS"
REDUCED="work_scale=0.5 max_train_frames=4 ucm_thresholds=0.2,0.4,0.6,0.8 max_passes=5 slack_weights=1 cnn_epochs=3 boundary_rounds=20 boundary_pixels=2000"
SETS=""
for kv in $REDUCED; do SETS="$SETS --set $kv"; done
METHODS="${GLOBAL_CUT_METHODS:-instance-global-seg-cnn instance-global-seg-cnn-hamming instance-global-seg-sift}"
echo "global tree cut: REDUCED protocol ($REDUCED, i.e. C fixed, not chosen on validation; Table 5.3: half resolution, 12 annotated frames, 3 CNN epochs); the CNN is trained from scratch, not pretrained"

run_methods() {  # train + predict all methods in one process, then score each: one summary line
    local list
    list=$(echo $METHODS | tr ' ' ',')
    $PY -m nyud.baselines.segmentation.global_demo --dataset "$DATASET" --methods "$list" $SETS \
        --models "$MODELS" --submissions "$SUBS" --diagnostics "$RESULTS"
    for method in $METHODS; do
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
}

run_table53() {
    $PY -m nyud.baselines.segmentation.region_features_table "$DATASET" -o "$RESULTS/table-5.3.md" \
        --scale 0.5 --cnn-epochs 3 --max-frames 12 --record --db "$DEMO/leaderboard.sqlite" \
        --reduced "half-resolution frames, 12 annotated frames, 3 CNN epochs, one random split in thirds"
    echo "  Table 5.3 (reduced protocol): $RESULTS/table-5.3.md"
}

# two jobs, one per core; each job's output is printed when it ends, a failing job fails the stage
pids=()
for job in run_methods run_table53; do
    ( $job ) > "$LOGS/$job.log" 2>&1 &
    pids+=("$!:$LOGS/$job.log")
done
for entry in "${pids[@]}"; do
    pid=${entry%%:*}; log=${entry#*:}
    if wait "$pid"; then cat "$log"; else cat "$log" >&2; echo "stage 55: job failed ($log)" >&2; exit 1; fi
done
{
  echo "global tree cut: $RESULTS/instance-global-*.json (Tables 5.4/5.5 rows, recorded in $DEMO/leaderboard.sqlite; reduced protocol)"
  echo "global tree cut: $RESULTS/table-5.3.md (Table 5.3 on ground-truth regions, recorded in $DEMO/leaderboard.sqlite; reduced protocol)"
} >> "$DEMO/OUTPUTS.txt"

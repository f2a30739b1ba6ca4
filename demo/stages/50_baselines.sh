#!/usr/bin/env bash
# Stage 50 (baselines): thesis Tables 7.3 and 7.4 on synthetic@1.0.0, ground-truth regions and
# (when chapter 5's instance-greedy-rgbd is registered) its final segmentation.
# Every built-in support/structure method is trained on the default split's train part,
# predicts the test part, and is scored (and recorded on the leaderboard) by `nyud score`.
# Features are extracted once and shared through a cache (budget 120 s).
# Reduced protocol: the SIFT dictionary has 64 atoms here (the reference's and the benchmark
# preset's K = 1000 does not fit the demo's budget); the tables say so.
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
CACHE="$DEMO/cache/baseline-features"
DEMO_SET=(--set sift_atoms=64)
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
METHODS="support-image-plane-rules support-structure-class-rules support-classifier support-lp structure-classifier structure-lp"
SEG_METHOD=instance-greedy-rgbd
SEG=""
if $NYUD baseline list | grep -q "^$SEG_METHOD "; then
    SEG="$SUBS/$SEG_METHOD"
    if [ ! -e "$SEG" ]; then   # an earlier stage may have made it already
        $NYUD --quiet baseline fit "$SEG_METHOD" --dataset "$DATASET" --split-set default -o "$MODELS/$SEG_METHOD.zip"
        $NYUD --quiet baseline predict "$SEG_METHOD" --model "$MODELS/$SEG_METHOD.zip" --dataset "$DATASET" \
            --split test -o "$SEG"
    fi
else
    echo "   (Segmentation columns left out: $SEG_METHOD is not registered)"
fi
for method in $METHODS; do
    $NYUD --quiet baseline fit "$method" --dataset "$DATASET" --split-set default --cache "$CACHE" \
        "${DEMO_SET[@]}" -o "$MODELS/$method.zip"
    $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.zip" --dataset "$DATASET" \
        --split test --cache "$CACHE" --diagnostics "$RESULTS/$method.diagnostics.json" -o "$SUBS/$method"
    $NYUD --quiet score "$SUBS/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null
    if [ -n "$SEG" ]; then
        $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.zip" --dataset "$DATASET" \
            --split test --cache "$CACHE" --segmentation "$SEG" \
            --diagnostics "$RESULTS/$method.segmentation.diagnostics.json" -o "$SUBS/$method.segmentation"
        $NYUD --quiet score "$SUBS/$method.segmentation" --split test -o "$RESULTS/$method.segmentation.json" \
            --record --db "$DEMO/leaderboard.sqlite" > /dev/null
    fi
done
$PY -m nyud.baselines.tables "$RESULTS" -o "$RESULTS/tables-7.3-7.4.md" \
    --note "demo protocol: SIFT dictionary of 64 atoms (the thesis and the benchmark preset: 1000)"
cat "$RESULTS/tables-7.3-7.4.md"
{
  echo "baselines: $RESULTS/tables-7.3-7.4.md (thesis Tables 7.3 and 7.4 on $DATASET)"
  echo "baselines: $RESULTS/<method>.json, <method>.segmentation.json (nyud score results, recorded in $DEMO/leaderboard.sqlite)"
  echo "baselines: $MODELS/<method>.zip (trained model artifacts), $SUBS/<method> (submissions)"
} >> "$DEMO/OUTPUTS.txt"

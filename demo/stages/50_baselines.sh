#!/usr/bin/env bash
# Stage 50 (baselines): thesis Tables 7.3 and 7.4 on synthetic@1.0.0 with ground-truth regions.
# Every built-in support/structure method is trained on the default split's train part,
# predicts the test part, and is scored (and recorded on the leaderboard) by `nyud score`.
# Features are extracted once and shared through a cache (budget 120 s).
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
CACHE="$DEMO/cache/baseline-features"
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
METHODS="support-image-plane-rules support-structure-class-rules support-classifier support-lp structure-classifier structure-lp"
for method in $METHODS; do
    $NYUD --quiet baseline fit "$method" --dataset "$DATASET" --split-set default --cache "$CACHE" \
        -o "$MODELS/$method.zip"
    $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.zip" --dataset "$DATASET" \
        --split test --cache "$CACHE" --diagnostics "$RESULTS/$method.diagnostics.json" -o "$SUBS/$method"
    $NYUD --quiet score "$SUBS/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null
done
$PY -m nyud.baselines.tables "$RESULTS" -o "$RESULTS/tables-7.3-7.4.md"
cat "$RESULTS/tables-7.3-7.4.md"
{
  echo "baselines: $RESULTS/tables-7.3-7.4.md (thesis Tables 7.3 and 7.4 on $DATASET, ground-truth regions)"
  echo "baselines: $RESULTS/<method>.json (nyud score results, recorded in $DEMO/leaderboard.sqlite)"
  echo "baselines: $MODELS/<method>.zip (trained model artifacts), $SUBS/<method> (submissions)"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 52 (semantic, thesis ch.4): a REDUCED protocol of Tables 4.1-4.3 on synthetic@1.0.0 —
# the three models of Figure 4.5 (RGB-SIFT S_RGB + CRF, RGBD-SIFT + CRF, RGBD-SIFT + 3D priors +
# CRF) on three of the ten random 60/40 split sets (random_00..02), with the appearance network
# trained for at most SEMANTIC_MLP_ITER epochs (default 30; the full protocol: 200) to fit the
# stage's ~2 minute budget. Classes: the derived `nyuv1` set (NYU V1's 12 classes + background;
# the thesis never names the 12). The full protocol (26 methods x 10 split sets) is
# `nyud reproduce --preset benchmark`. Results are recorded in $DEMO/leaderboard.sqlite; stage 90
# draws Tables 4.1-4.3 and Figure 4.5 beside the thesis's NYU V1 numbers.
set -euo pipefail
DATASET="${SEMANTIC_DATASET:-synthetic@1.0.0}"
SPLIT_SETS="${SEMANTIC_SPLIT_SETS:-random_00 random_01 random_02}"
METHODS="${SEMANTIC_METHODS:-semantic-rgb-sift-srgb-crf semantic-rgbd-sift-crf semantic-rgbd-sift-3d-prior-crf}"
ITER="${SEMANTIC_MLP_ITER:-30}"
MODELS="$DEMO/models/semantic"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results/semantic"
CACHE="$DEMO/cache/semantic-features"
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
echo "semantic: REDUCED protocol: $(echo $METHODS | wc -w) methods x split sets [$SPLIT_SETS], MLP <= $ITER epochs"
first=1
for split_set in $SPLIT_SETS; do
    for method in $METHODS; do
        # frame features are extracted once (2 dask workers) and shared through the cache
        workers=1; [ "$first" = 1 ] && workers=2
        first=0
        $NYUD --quiet baseline fit "$method" --dataset "$DATASET" --split-set "$split_set" --cache "$CACHE" \
            --workers "$workers" --set mlp_max_iter="$ITER" -o "$MODELS/$method.$split_set.zip"
        $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.$split_set.zip" --dataset "$DATASET" \
            --split-set "$split_set" --split test --cache "$CACHE" --workers "$workers" \
            --diagnostics "$RESULTS/$method.$split_set.diagnostics.json" -o "$SUBS/$method.$split_set"
        $NYUD --quiet score "$SUBS/$method.$split_set" --split test -o "$RESULTS/$method.$split_set.json" \
            --record --db "$DEMO/leaderboard.sqlite" > /dev/null
        $PY - "$RESULTS/$method.$split_set.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"semantic: {r['method']:34s} {r['split_set']}: class accuracy {100 * r['metrics']['class_accuracy']:.1f}%"
      f" (pixel {100 * r['metrics']['pixel_accuracy']:.1f}%), classes {r.get('class_set', '?')}")
PY
    done
done
{
  echo "semantic: $RESULTS/<method>.<split set>.json (REDUCED: 3 methods x 3 split sets; nyuv1 classes, derived)"
  echo "semantic: Tables 4.1-4.3 / Figure 4.5 beside the thesis's NYU V1 numbers: stage 90 (leaderboard tables, plots)"
} >> "$DEMO/OUTPUTS.txt"

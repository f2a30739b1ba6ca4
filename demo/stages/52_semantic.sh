#!/usr/bin/env bash
# Stage 52 (semantic, thesis ch.4): a REDUCED protocol of Tables 4.1-4.3 on synthetic@1.0.0 —
# the three models of Figure 4.5 (RGB-SIFT S_RGB + CRF, RGBD-SIFT + CRF, RGBD-SIFT + 3D priors +
# CRF) on ONE of the ten random 60/40 split sets (random_00; SEMANTIC_SPLIT_SETS lists more), with
# the appearance network trained for at most SEMANTIC_MLP_ITER epochs (default 30; the full
# protocol: 200) to fit the stage's budget (75 s wall on 2 idle cores). Classes: the derived `nyuv1`
# set (NYU V1's 12 classes + background; the thesis never names the 12). The models run in two
# parallel lanes (one core each) sharing one feature, dictionary and appearance-network cache
# (lane 2's two RGBD-SIFT models train one network): 160 CPU-s in all, 363 MB peak RSS (measured
# at load ~29, session 3; session 2's 183 loaded CPU-s were 136 idle, so ~120 CPU-s and ~70 s
# wall on 2 idle cores, estimated). The full protocol
# (26 methods x 10 split sets) is `nyud reproduce --preset benchmark`. Results are recorded in
# $DEMO/leaderboard.sqlite; stage 90 draws Tables 4.1-4.3 and Figure 4.5 beside the thesis's
# NYU V1 numbers (marked "reported in the thesis").
set -euo pipefail
DATASET="${SEMANTIC_DATASET:-synthetic@1.0.0}"
SPLIT_SETS="${SEMANTIC_SPLIT_SETS:-random_00}"
ITER="${SEMANTIC_MLP_ITER:-30}"
# lane 1 and lane 2 run side by side; RGBD-SIFT's two models share one dictionary (lane 2)
LANE1="${SEMANTIC_LANE1:-semantic-rgb-sift-srgb-crf}"
LANE2="${SEMANTIC_LANE2:-semantic-rgbd-sift-crf semantic-rgbd-sift-3d-prior-crf}"
MODELS="$DEMO/models/semantic"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results/semantic"
CACHE="$DEMO/cache/semantic-features"
LOGS="$DEMO/logs/semantic"
mkdir -p "$MODELS" "$SUBS" "$RESULTS" "$LOGS"
n_sets=$(echo $SPLIT_SETS | wc -w)
n_methods=$(echo $LANE1 $LANE2 | wc -w)
echo "semantic: REDUCED protocol: $n_methods methods x $n_sets of 10 split sets [$SPLIT_SETS], MLP <= $ITER epochs," \
     "classes nyuv1 (derived)"

run_one() {  # method split_set: fit, predict, score (one core)
    local method=$1 split_set=$2
    $NYUD --quiet baseline fit "$method" --dataset "$DATASET" --split-set "$split_set" --cache "$CACHE" \
        --workers 1 --set mlp_max_iter="$ITER" -o "$MODELS/$method.$split_set.zip"
    $NYUD --quiet baseline predict "$method" --model "$MODELS/$method.$split_set.zip" --dataset "$DATASET" \
        --split-set "$split_set" --split test --cache "$CACHE" --workers 1 \
        --diagnostics "$RESULTS/$method.$split_set.diagnostics.json" -o "$SUBS/$method.$split_set"
    $NYUD --quiet score "$SUBS/$method.$split_set" --split test -o "$RESULTS/$method.$split_set.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null
}

lane() {  # methods...: every split set of each, in order, on one core
    export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
    for split_set in $SPLIT_SETS; do
        for method in "$@"; do
            run_one "$method" "$split_set"
        done
    done
}

lane $LANE1 > "$LOGS/lane1.log" 2>&1 &
pid1=$!
lane $LANE2 > "$LOGS/lane2.log" 2>&1 &
pid2=$!
status=0
wait $pid1 || { status=1; echo "semantic: lane 1 FAILED ($LANE1):"; tail -5 "$LOGS/lane1.log"; }
wait $pid2 || { status=1; echo "semantic: lane 2 FAILED ($LANE2):"; tail -5 "$LOGS/lane2.log"; }
[ "$status" = 0 ] || exit 1

$PY - "$RESULTS" $SPLIT_SETS -- $LANE1 $LANE2 <<'PY'
import json, sys
from pathlib import Path
args = sys.argv[2:]
sets, methods = args[:args.index("--")], args[args.index("--") + 1:]
for method in methods:
    for split_set in sets:
        r = json.loads((Path(sys.argv[1]) / f"{method}.{split_set}.json").read_text())
        d = json.loads((Path(sys.argv[1]) / f"{method}.{split_set}.diagnostics.json").read_text())["frames"]
        cpu = sorted(f.get("crf_cpu_seconds", 0.0) for f in d.values())
        print(f"semantic: {method:34s} {split_set}: class accuracy {100 * r['metrics']['class_accuracy']:.1f}%"
              f" (pixel {100 * r['metrics']['pixel_accuracy']:.1f}%), {len(d)} test frames,"
              f" CRF median {cpu[len(cpu) // 2]:.2f} CPU-s/frame")
PY
echo "semantic: thesis (NYU V1, reported in the thesis, not comparable data): Tables 4.1-4.3 in stage 90's tables"
{
  echo "semantic: $RESULTS/<method>.<split set>.json (REDUCED: $n_methods methods x $n_sets of 10 split sets [$SPLIT_SETS]," \
       "MLP <= $ITER epochs; nyuv1 classes, derived)"
  echo "semantic: Tables 4.1-4.3 / Figure 4.5 beside the thesis's NYU V1 numbers: stage 90 (leaderboard tables, plots)"
} >> "$DEMO/OUTPUTS.txt"

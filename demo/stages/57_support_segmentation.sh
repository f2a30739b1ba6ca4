#!/usr/bin/env bash
# Stage 57 (support on segmentations): the Segmentation columns of thesis Tables 7.3 and 7.4.
# Every support/structure method is trained and run on chapter 5's final greedy segmentation
# (instance-greedy-rgbd, trained by stage 54), as the ECCV'12 code does: the training frames'
# segments get the ground truth transferred onto them (section 7.3.1, IoU > 0.25) and the
# classifiers are trained on those; the test frames' segments (stage 54's submission) are
# predicted and scored by `nyud score`, which transfers the test ground truth the same way.
# Then the four-column tables are written.
# Reduced protocol: stage 54's segmentation model (trained on 4 frames); the Segmentation-column
# classifiers are trained on the segments of the first $SEG_TRAIN_FRAMES training frames only
# (segmenting all 18 with instance-greedy-rgbd costs ~155 CPU s, over the stage's budget); the
# demo's 64-atom SIFT dictionary (the thesis and the benchmark preset: 1000), learned from 4,000
# of those frames' descriptors (default 10,000; the learning was ~40 % of the stage's CPU). The
# tables say so. Features are extracted, and the first method predicted, on 2 dask workers.
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
RESULTS="$DEMO/results"
SEG_METHOD=instance-greedy-rgbd
SEG_MODEL="$DEMO/models/$SEG_METHOD.zip"
SEG_TEST="$DEMO/submissions/$SEG_METHOD"
SEG_TRAIN="$DEMO/submissions/$SEG_METHOD.train"
SEG_TRAIN_FRAMES="${SEG_TRAIN_FRAMES:-6}"
if [ ! -e "$SEG_MODEL" ] || [ ! -e "$SEG_TEST" ]; then
    echo "   (Segmentation columns left out: no $SEG_METHOD model and test submission from stage 54)"
    exit 0
fi
# the training frames' segmentation (stage 54 predicts the test frames only): the first
# $SEG_TRAIN_FRAMES training frames (REDUCED)
$NYUD --quiet baseline predict "$SEG_METHOD" --model "$SEG_MODEL" --dataset "$DATASET" \
    --split train --frames "$SEG_TRAIN_FRAMES" --workers 2 -o "$SEG_TRAIN"
$PY -m nyud.baselines.support.run_tables --dataset "$DATASET" --out "$DEMO" --workers 2 --set sift_atoms=64 \
    --set sift_dictionary_samples=4000 \
    --train-frames "$SEG_TRAIN_FRAMES" --segmentation-train "$SEG_TRAIN" --segmentation-test "$SEG_TEST"
$PY -m nyud.baselines.tables "$RESULTS" -o "$RESULTS/tables-7.3-7.4.md" \
    --note "REDUCED demo protocol: SIFT dictionary of 64 atoms (the thesis and the benchmark preset: 1000)" \
    --note "Segmentation columns: $SEG_METHOD of demo stage 54 (REDUCED: trained on 4 frames); the support/structure classifiers are trained on its segments of the first $SEG_TRAIN_FRAMES training frames (REDUCED; the full protocol: every training frame) with the ground truth transferred (IoU > 0.25), as the ECCV'12 code; their SIFT dictionary is learned from 4,000 descriptors (REDUCED; default 10,000)"
cat "$RESULTS/tables-7.3-7.4.md"
{
  echo "support on segmentations: $RESULTS/tables-7.3-7.4.md (all four columns), $RESULTS/<method>.segmentation.json"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 50 (baselines): thesis Tables 7.3 and 7.4 on synthetic@1.0.0, ground-truth regions.
# Every built-in support/structure method is trained on the default split's train part,
# predicts the test part, and is scored (and recorded on the leaderboard) by `nyud score`:
# the same `nyud baseline fit / predict` and `nyud score` commands, run in one Python process
# (nyud.baselines.support.run_tables) so the libraries load once; features are extracted once
# (2 dask workers) and shared through a cache. The Segmentation columns follow in stage 57,
# once stage 54 has trained the segmentation.
# Reduced protocol: the SIFT dictionary has 64 atoms here (the reference's and the benchmark
# preset's K = 1000 does not fit the demo's budget of ~2 min); the tables say so.
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
RESULTS="$DEMO/results"
$PY -m nyud.baselines.support.run_tables --dataset "$DATASET" --out "$DEMO" --workers 2 --set sift_atoms=64
$PY -m nyud.baselines.tables "$RESULTS" -o "$RESULTS/tables-7.3-7.4.md" \
    --note "REDUCED demo protocol: SIFT dictionary of 64 atoms (the thesis and the benchmark preset: 1000)" \
    --note "Segmentation columns: filled in by demo stage 57 (after stage 54 trains the segmentation)"
cat "$RESULTS/tables-7.3-7.4.md"
{
  echo "baselines: $RESULTS/tables-7.3-7.4.md (thesis Tables 7.3 and 7.4 on $DATASET)"
  echo "baselines: $RESULTS/<method>.json (nyud score results, recorded in $DEMO/leaderboard.sqlite)"
  echo "baselines: $DEMO/models/<method>.zip (trained model artifacts), $DEMO/submissions/<method> (submissions)"
} >> "$DEMO/OUTPUTS.txt"

#!/usr/bin/env bash
# Stage 56 (exemplar-based instance segmentation, thesis chapter 6 and Appendix A) on synthetic@1.0.0:
# Table 6.3's subselection model, Table 6.4's superpixel rows, Table 6.5's two-stage and joint
# (MPLP) models. REDUCED PROTOCOL (budget ~2 min on 2 cores): frames at a quarter of their
# resolution (work_scale=0.25; SLIC superpixels scale with it: 2000 x 0.25^2 = 125), the first
# 6 training frames (2 of them held out for validation: tau from {0.5, 1}; the §6.4 scale factors
# fixed at 1, not searched), UCM levels 0.3/0.6/0.9, 4 BCFW passes per stage, 10 MPLP passes.
# The pixel rows of Table 6.4 are left out here (EXEMPLAR_METHODS adds them). The full protocol
# is `nyud reproduce --preset benchmark` (the methods' default configs, work_scale=1).
set -euo pipefail
DATASET="${BASELINE_DATASET:-synthetic@1.0.0}"
MODELS="$DEMO/models"
SUBS="$DEMO/submissions"
RESULTS="$DEMO/results"
mkdir -p "$MODELS" "$SUBS" "$RESULTS"
REDUCED="work_scale=0.25 max_train_frames=6 validation_fraction=0.34 ucm_thresholds=0.3,0.6,0.9 bcfw_passes=4 max_count=3 boundary_rounds=10 boundary_pixels=2000 assignment_passes=4 mplp_passes=10 tau_grid=0.5,1 exemplar_scale_grid=1 pairwise_scale_grid=1 ilp_time_limit=10"
METHODS="${EXEMPLAR_METHODS:-instance-exemplar-subselection,instance-exemplar-superpixels-input,instance-exemplar-superpixels,instance-exemplar-two-stage,instance-exemplar-joint-ua,instance-exemplar-joint-uap}"
SETS=""
for kv in $REDUCED; do SETS="$SETS --set $kv"; done
echo "exemplars: REDUCED protocol ($REDUCED)"
$PY -m nyud.baselines.instance.demo --dataset "$DATASET" --models "$MODELS" --submissions "$SUBS" \
    --diagnostics "$RESULTS" --workers 1 --methods "$METHODS" $SETS
for method in ${METHODS//,/ }; do
    $NYUD --quiet score "$SUBS/$method" --split test -o "$RESULTS/$method.json" \
        --record --db "$DEMO/leaderboard.sqlite" > /dev/null
done
$PY - "$RESULTS" "$METHODS" "$REDUCED" <<'PY' | tee "$RESULTS/chapter6-demo.md"
import json, sys
from pathlib import Path
r, methods, reduced = Path(sys.argv[1]), sys.argv[2].split(","), sys.argv[3]
thesis = {  # reported in the thesis (NYU Depth V2, Tables 6.3-6.5): weighted / unweighted coverage
    "instance-exemplar-subselection": "61.7 / 42.2 (purity 77.5)",
    "instance-exemplar-superpixels-input": "68.5 / 54.5", "instance-exemplar-superpixels": "74.5 / 56.6",
    "instance-exemplar-pixels-input": "67.6 / 58.3", "instance-exemplar-pixels": "74.0 / 60.5",
    "instance-exemplar-two-stage": "63.0 / 43.3", "instance-exemplar-joint-ua": "62.4 / 42.5",
    "instance-exemplar-joint-uap": "62.9 / 44.4"}
print(f"Chapter 6 on the demo data: REDUCED protocol ({reduced}); synthetic scenes, not comparable with the thesis")
print()
print("| method | weighted cov. | unweighted cov. | purity | predict CPU s/frame, median (the first row pays for the frame's tree) | reported in the thesis (NYU v2) |")
print("|---|---|---|---|---|---|")
for m in methods:
    x = json.loads((r / f"{m}.json").read_text())["metrics"]
    d = json.loads((r / f"{m}.diagnostics.json").read_text())["frames"]
    cpu = sorted(f["cpu_seconds"] for f in d.values())
    print(f"| {m} | {100 * x['weighted_coverage']:.1f} | {100 * x['unweighted_coverage']:.1f} | "
          f"{100 * x.get('purity', float('nan')):.1f} | {cpu[len(cpu) // 2]:.2f} | {thesis.get(m, '')} |")
# Tables 6.3/6.5's chapter-5 rows: the registered tree-cutting baselines scored on the same test
# frames by earlier stages (their own reduced protocols), when they ran
ch5 = {"instance-greedy-rgbd": ("Table 6.5 Greedy (stage 54)", "61.2 / 50.5"),
       "instance-global-seg-gt-cnn": ("Tables 6.3/6.5 Tree Cutting Complete / Global", "62.8 / 47.3 (purity 73.6)"),
       "instance-global-seg-gt-cnn-incomplete": ("Table 6.3 Tree Cutting Incomplete", "53.3 / 38.6 (purity 75.5)")}
for m, (label, rep) in ch5.items():
    f = r / f"{m}.json"
    if f.exists():
        x = json.loads(f.read_text())["metrics"]
        print(f"| {m}: {label} | {100 * x['weighted_coverage']:.1f} | {100 * x['unweighted_coverage']:.1f} | "
              f"{100 * x.get('purity', float('nan')):.1f} | (chapter 5) | {rep} |")
PY
{
  echo "exemplars: $RESULTS/chapter6-demo.md (Tables 6.3-6.5 rows, REDUCED protocol), $RESULTS/instance-exemplar-*.json (recorded in $DEMO/leaderboard.sqlite)"
} >> "$DEMO/OUTPUTS.txt"

# Annotations: the synthetic annotators' LabelMe XML polygons + support files become an
# annotation folder in the NYU V2 vocabulary (label + instance maps, support relations keyed by
# (label, instance)); the relations are validated, exported in the NYU support_labels.mat form
# and one frame's relations are drawn over its image.
# Default overlap rule (later polygon on top, as LabelMe): the synthetic annotators list every
# occluder after what it occludes, so file order recovers the true masks (measured on the demo
# set: at least 97.9 % per frame, mean 99.0 %, of labelled pixels agree with the truth; every wrong
# pixel within 5 px of a true boundary; no object lost, all 468 support relations kept).
ANN="$DEMO/annotations"
# (the import itself was run by `nyud reproduce` in stage 10: $ANN/import-report.json)
"$PY" - "$ANN/import-report.json" <<'PY' | tee "$DEMO/labelme-import.txt"
import json, sys
report = json.load(open(sys.argv[1]))
# the summary line of the import, and where its warnings are listed one by one
print(f"   labelme import: {report['summary']}; every problem is listed in {sys.argv[1]} ('problems')")
PY
"$NYUD" --quiet support validate "$ANN" | tee -a "$DEMO/labelme-import.txt"
"$NYUD" --quiet support export "$ANN" -o "$DEMO/support_labels.mat" | tee -a "$DEMO/labelme-import.txt"

# the frame with the most relations, drawn over its RGB image
FIRST="$("$PY" - "$ANN" <<'PY'
import sys
from nyud.annotations.io import iter_annotations
best = max(iter_annotations(sys.argv[1]), key=lambda a: (len(a.support), a.frame_id))
print(best.frame_id)
PY
)"
SCENE="${FIRST%%/*}"
STEM="${FIRST#*/}"
mkdir -p "$DEMO/figures"
"$NYUD" --quiet support show "$ANN/$FIRST.npz" --image "$DEMO/synth/labelme/$SCENE/$STEM.jpg" \
    -o "$DEMO/figures/support-$SCENE.png"
echo "annotations:             $ANN (report: $ANN/import-report.json; summary: $DEMO/labelme-import.txt)" >> "$DEMO/OUTPUTS.txt"
echo "support relations:       $DEMO/support_labels.mat (NYU form); figure: $DEMO/figures/support-$SCENE.png" >> "$DEMO/OUTPUTS.txt"

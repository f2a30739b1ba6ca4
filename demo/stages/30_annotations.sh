# Annotations: the synthetic annotators' LabelMe XML polygons + support files become an
# annotation folder in the NYU V2 vocabulary (label + instance maps, support relations keyed by
# (label, instance)); the relations are validated, exported in the NYU support_labels.mat form
# and one frame's relations are drawn over its image.
ANN="$DEMO/annotations"
"$NYUD" --quiet labelme import "$DEMO/synth/labelme" --support "$DEMO/synth/support" -o "$ANN" \
    2> "$DEMO/labelme-import-problems.txt" | tee "$DEMO/labelme-import.txt"
"$NYUD" --quiet support validate "$ANN" | tee -a "$DEMO/labelme-import.txt"
"$NYUD" --quiet support export "$ANN" -o "$DEMO/support_labels.mat" | tee -a "$DEMO/labelme-import.txt"

# the first imported frame, drawn over its RGB image
FIRST="$(cd "$ANN" && find . -mindepth 2 -maxdepth 2 -name '*.npz' | sort | head -n 1)"
FIRST="${FIRST#./}"
SCENE="${FIRST%%/*}"
STEM="$(basename "$FIRST" .npz)"
mkdir -p "$DEMO/figures"
"$NYUD" --quiet support show "$ANN/$FIRST" --image "$DEMO/synth/labelme/$SCENE/$STEM.jpg" \
    -o "$DEMO/figures/support-$SCENE.png"
echo "annotations:             $ANN (report: $ANN/import-report.json; summary: $DEMO/labelme-import.txt)" >> "$DEMO/OUTPUTS.txt"
echo "support relations:       $DEMO/support_labels.mat (NYU form); figure: $DEMO/figures/support-$SCENE.png" >> "$DEMO/OUTPUTS.txt"

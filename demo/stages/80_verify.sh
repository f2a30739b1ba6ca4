# Store: list the versions of the demo dataset and re-hash the built version.
"$NYUD" --quiet versions synthetic
"$NYUD" --quiet verify synthetic@1.0.0 | tee "$DEMO/verify.txt"
echo "dataset store:           $DATASETS (verified: $DEMO/verify.txt)" >> "$DEMO/OUTPUTS.txt"

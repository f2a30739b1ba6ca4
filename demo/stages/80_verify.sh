# Store: list the versions of the demo datasets and re-hash every version built (the main store
# and the scratch store of the .mat re-import).
set -euo pipefail
: > "$DEMO/verify.txt"
for store in "$DATASETS" "$DEMO/reimport-store"; do
    [ -d "$store" ] || continue
    for name in $(ls "$store"); do
        [ -d "$store/$name" ] || continue
        for version in $("$NYUD" --quiet versions "$name" --store "$store" --json \
                         | "$PY" -c 'import json, sys; print(" ".join(v["version"] for v in json.load(sys.stdin)))'); do
            "$NYUD" --quiet verify "$name@$version" --store "$store" | tee -a "$DEMO/verify.txt"
        done
    done
done
echo "dataset store:           $DATASETS (every version verified: $DEMO/verify.txt)" >> "$DEMO/OUTPUTS.txt"

# Store: list the versions of the demo datasets and re-hash every version built (the main store
# and the scratch store of the .mat re-import).
set -euo pipefail
: > "$DEMO/verify.txt"
checks=()   # "store|name@version", in store, name and version order
for store in "$DATASETS" "$DEMO/reimport-store"; do
    [ -d "$store" ] || continue
    for name in $(ls "$store"); do
        [ -d "$store/$name" ] || continue
        for version in $("$NYUD" --quiet versions "$name" --store "$store" --json \
                         | "$PY" -c 'import json, sys; print(" ".join(v["version"] for v in json.load(sys.stdin)))'); do
            checks+=("$store|$name@$version")
        done
    done
done
# the versions are re-hashed side by side (each reads only its own files), reported in order;
# a mismatch fails the stage as before (`wait` returns the failed verify's exit status)
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
pids=()
for k in "${!checks[@]}"; do
    check="${checks[$k]}"
    "$NYUD" --quiet verify "${check#*|}" --store "${check%%|*}" > "$tmp/$k" & pids+=($!)
done
for k in "${!checks[@]}"; do
    wait "${pids[$k]}"
    tee -a "$DEMO/verify.txt" < "$tmp/$k"
done
echo "dataset store:           $DATASETS (every version verified: $DEMO/verify.txt)" >> "$DEMO/OUTPUTS.txt"

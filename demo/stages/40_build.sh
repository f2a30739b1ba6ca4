# Build: the annotated, hole-filled frames + annotations (with support relations) become the
# versioned dataset synthetic@1.0.0, with three kinds of split sets (scene-disjoint default,
# train/val/test thirds, ten random scene-level 60/40 splits as in NYU V1).
FRAMES="$DEMO/frames-filled"
if [ ! -d "$FRAMES" ]; then
    # without the fill stage the frames have no in-painted depth; the export then writes
    # rawDepths as depths (--allow-unfilled) and says so
    echo "build: $FRAMES not found, building from $DEMO/frames (no filled depth)"
    FRAMES="$DEMO/frames"
    touch "$DEMO/.build-unfilled"
fi
CONFIG="$DEMO/split-config.json"
cat > "$CONFIG" <<'JSON'
{"seed": 0,
 "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6},
          {"name": "thirds", "kind": "thirds"},
          {"name": "random", "kind": "random", "count": 10, "train": 0.6, "by": "scene"}]}
JSON
"$NYUD" --quiet build --frames "$FRAMES" --annotations "$DEMO/annotations" \
    --name synthetic --version 1.0.0 --splits "$CONFIG" | tee "$DEMO/build.txt"
"$NYUD" --quiet split synthetic@1.0.0 --splits "$CONFIG" -o "$DEMO/splits.json" > /dev/null

# The rules at work (both are refused with exit 2 and leave the store unchanged):
REFUSED="$DEMO/build-refusals.txt"
: > "$REFUSED"
# 1. rebuilding the same inputs as 1.0.1: nothing changed, no new version
if "$NYUD" --quiet build --frames "$FRAMES" --annotations "$DEMO/annotations" \
    --name synthetic --version 1.0.1 --splits "$CONFIG" 2>> "$REFUSED"; then
    echo "build: a no-change rebuild was accepted (it must be refused)" >&2; exit 1
fi
# 2. a frame-level random split puts one scene in train and test
echo '{"sets": [{"name": "default", "kind": "random", "train": 0.6}]}' > "$DEMO/leaky-split.json"
"$NYUD" --quiet split synthetic@1.0.0 --splits "$DEMO/leaky-split.json" 2>> "$REFUSED" > /dev/null || true
sed 's/^/refused: /' "$REFUSED"
echo "dataset build:           $DEMO/build.txt (synthetic@1.0.0; splits: $DEMO/splits.json; refusals: $REFUSED)" >> "$DEMO/OUTPUTS.txt"

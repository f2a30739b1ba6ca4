# Build: the annotated, hole-filled frames + annotations (with support relations) become the
# versioned dataset synthetic@1.0.0, with three kinds of split sets (scene-disjoint default,
# train/val/test thirds, ten random scene-level 60/40 splits as in NYU V1), the true support
# extents and the scene-completion truth.
FRAMES="$DEMO/frames-filled"
if [ ! -d "$FRAMES" ]; then
    # without the fill stage the frames have no in-painted depth; the export then writes
    # rawDepths as depths (--allow-unfilled) and says so
    echo "build: $FRAMES not found, building from $DEMO/frames (no filled depth)"
    FRAMES="$DEMO/frames"
    touch "$DEMO/.build-unfilled"
fi
CONFIG="$DEMO/split-config.json"   # written by `nyud reproduce`
# synthetic@1.0.0 itself was built by `nyud reproduce` (stage 10) from $CONFIG
REFUSED="$DEMO/build-refusals.txt"
: > "$REFUSED"
EXTENTS=()
[ -d "$DEMO/synth/extents" ] && EXTENTS=(--extents "$DEMO/synth/extents")
[ -d "$DEMO/synth/completion" ] && EXTENTS+=(--completion "$DEMO/synth/completion")
# The rules at work: two deliberate mistakes, both refused with exit 2, the store unchanged:
# 1. rebuilding the same inputs as 1.0.1 (nothing changed, so there is no new version) and
# 2. a frame-level random split that puts one scene in train and test.
# The rebuild (it reads and hashes every frame: most of the stage) runs beside the listing and
# the split commands, which only read the store; the output keeps its order.
"$NYUD" --quiet build --frames "$FRAMES" --annotations "$DEMO/annotations" \
    --name synthetic --version 1.0.1 --splits "$CONFIG" "${EXTENTS[@]}" 2> "$DEMO/.refusal" & rebuild=$!
"$NYUD" --quiet versions synthetic | tee "$DEMO/build.txt"
"$NYUD" --quiet split synthetic@1.0.0 --splits "$CONFIG" -o "$DEMO/splits.json" > /dev/null
echo '{"sets": [{"name": "default", "kind": "random", "train": 0.6}]}' > "$DEMO/leaky-split.json"
leaky=0
"$NYUD" --quiet split synthetic@1.0.0 --splits "$DEMO/leaky-split.json" 2> "$DEMO/.refusal-leaky" > /dev/null || leaky=$?
if wait "$rebuild"; then
    echo "build: a no-change rebuild was accepted (it must be refused)" >&2; exit 1
fi
sed 's/^/refused (expected: the same inputs are the same version, no 1.0.1): /' "$DEMO/.refusal" | tee -a "$REFUSED"
if [ "$leaky" -eq 0 ]; then
    echo "   (this frame-level random split happened to keep every scene in one part, so it was accepted)"
else
    sed 's/^/refused (expected: frames of one scene in train and test leak): /' "$DEMO/.refusal-leaky" | tee -a "$REFUSED"
fi
rm -f "$DEMO/.refusal" "$DEMO/.refusal-leaky"
echo "dataset build:           $DEMO/build.txt (synthetic@1.0.0; splits: $DEMO/splits.json; refusals: $REFUSED)" >> "$DEMO/OUTPUTS.txt"

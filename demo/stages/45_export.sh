# Export synthetic@1.0.0 for existing NYU users: nyu_depth_v2_labeled.mat (+ splits.mat,
# support_labels.mat), PNG folders and COCO JSON; then read them back the way public code does
# and import the .mat again (round trip into a scratch store).
OUT="$DEMO/export"
UNFILLED=""
if [ -e "$DEMO/.build-unfilled" ]; then UNFILLED="--allow-unfilled"; fi
# the three exports read the store side by side (one per core; each fails the stage on its own)
"$NYUD" --quiet export synthetic@1.0.0 --format png -o "$OUT/png" & png=$!
"$NYUD" --quiet export synthetic@1.0.0 --format coco -o "$OUT/coco" & coco=$!
"$NYUD" --quiet export synthetic@1.0.0 --format nyu-mat -o "$OUT/nyu-mat" $UNFILLED
wait "$png"
wait "$coco"
"$PY" - "$OUT" > "$OUT/check.txt" <<'PY'
import contextlib, io, sys
import h5py, numpy as np, scipy.io
from pycocotools.coco import COCO
out = sys.argv[1]
with h5py.File(f"{out}/nyu-mat/nyu_depth_v2_labeled.mat", "r") as f:   # as TFDS/NICR read it
    n = f["accelData"].shape[1]
    image = np.transpose(f["images"][0]); depth = np.transpose(f["depths"][0])
    names = ["".join(map(chr, f[r][:, 0])) for r in f["names"][0]]
    scene = "".join(map(chr, f[f["scenes"][0, 0]][:, 0]))
    print(f"nyu-mat: {n} frames, images {f['images'].shape} {f['images'].dtype}, "
          f"depths {f['depths'].shape} {f['depths'].dtype}, labels {f['labels'].dtype}, "
          f"{len(names)} names; frame 1: {image.shape} from {scene}, depth {depth.min():.2f}..{depth.max():.2f} m")
s = scipy.io.loadmat(f"{out}/nyu-mat/splits.mat")
print(f"splits.mat: trainNdxs {s['trainNdxs'].shape} {s['trainNdxs'].dtype}, testNdxs {s['testNdxs'].shape}")
sup = scipy.io.loadmat(f"{out}/nyu-mat/support_labels.mat")["supportLabels"]
print(f"support_labels.mat: {sup.shape[0]} images, {sum(c.shape[0] for c in sup.ravel())} rows")
with contextlib.redirect_stdout(io.StringIO()):   # pycocotools prints progress chatter
    coco = COCO(f"{out}/coco/annotations/instances_all.json")
print(f"coco: {len(coco.getImgIds())} images, {len(coco.getAnnIds())} instance masks, {len(coco.getCatIds())} categories")
PY
cat "$OUT/check.txt"
"$NYUD" --quiet import nyu-mat "$OUT/nyu-mat/nyu_depth_v2_labeled.mat" --name synthetic-from-mat \
    --version 1.0.0 --splits "$OUT/nyu-mat/splits.mat" --support "$OUT/nyu-mat/support_labels.mat" \
    --store "$DEMO/reimport-store" | tee -a "$OUT/check.txt"
echo "exports:                 $OUT/{nyu-mat,png,coco} (read back: $OUT/check.txt)" >> "$DEMO/OUTPUTS.txt"
# A new version of the re-imported dataset with other splits: a patch change, checked against
# its parent, its CHANGELOG written from the diff (in the scratch store, so synthetic@1.0.0
# stays the latest version of the main store).
echo "   re-import as 1.0.1 with other split sets (train/val/test thirds instead of the .mat's"
echo "   train/test): same frames and labels, only the splits change, so the rules make it a patch version"
"$NYUD" --quiet split synthetic-from-mat@1.0.0 --splits thirds --new-version 1.0.1 \
    --store "$DEMO/reimport-store" | tail -n 1 | tee -a "$OUT/check.txt"
head -n 8 "$DEMO/reimport-store/synthetic-from-mat/1.0.1/CHANGELOG.md" | cut -c1-160 >> "$OUT/check.txt"

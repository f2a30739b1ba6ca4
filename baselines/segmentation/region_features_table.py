"""Thesis Table 5.3: region descriptors compared on ground-truth instance regions (section 5.9.3).

Protocol (as the thesis's): the annotated frames of a dataset version are split at random into
train / validation / test thirds (fixed seed; this experiment's own split, as in the thesis, not
the dataset's split sets); every ground-truth instance region whose tight box is at least 20 px
in a dimension is one sample, labelled with its inst20 class (section 5.9). Per row: features of
every region, per-feature standardisation on the training regions, a linear softmax classifier
with L2 regularisation (scikit-learn ``LogisticRegression``) whose ``C`` is chosen by accuracy on
the validation third, then accuracy and the confusion matrix's mean diagonal (mean per-class
recall over the classes present in the test third) on the test third.

Rows (leaderboard names of Table 5.3): the three window maskings (CNN features of
:mod:`nyud.baselines.features.cnn`), the 128-D non-SIFT "RGBD features" of Table 7.2, sparse-coded
SIFT + RGBD features, and each window masking + RGBD features. The window CNN is the small
network trained from scratch on the training third's windows (masked as the row says, with the
section 5.9.3 flips and scales) — **not the thesis's ImageNet-pretrained network** — unless an
ONNX model is given (``--cnn-model``), which is then used as is.

Run: ``python -m nyud.baselines.segmentation.region_features_table NAME@VERSION -o table.md``
(``--record`` also stores one result per row in the leaderboard's results store, task
``region-classes``, provenance "reported": :func:`table_results`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from nyud.baselines.features.windows import MASKINGS, region_windows
from nyud.baselines.segmentation.global_methods import INST20, frame_base

ROWS = (
    ("Normal Windows", "region-features-normal-windows", ("normal",), False),
    ("Mask-Blurred Windows", "region-features-mask-blurred-windows", ("blurred",), False),
    ("Masked Windows [13]", "region-features-masked-windows", ("masked",), False),
    ("RGBD Features [32]", "region-features-rgbd", (), True),
    ("Sparse Coded Sift + RGBD Features [38]", "region-features-sift-rgbd", ("sift",), True),
    ("Unblurred Windows + RGBD Features", "region-features-unblurred-windows-rgbd", ("normal",), True),
    ("Mask-Blurred Windows + RGBD Features", "region-features-mask-blurred-windows-rgbd", ("blurred",), True),
    ("Masked Windows + RGBD Features", "region-features-masked-windows-rgbd", ("masked",), True),
)
C_GRID = (0.01, 0.1, 1.0, 10.0)


def split_thirds(n: int, seed: int) -> np.ndarray:
    """Part 0 (train), 1 (validation) or 2 (test) of each of ``n`` frames: equal random thirds."""
    order = np.random.default_rng(seed).permutation(n)
    part = np.empty(n, np.int64)
    part[order] = np.arange(n) * 3 // n
    return part


def mean_diagonal(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean of the row-normalised confusion matrix's diagonal over the classes present."""
    classes = np.unique(y_true)
    return float(np.mean([np.mean(y_pred[y_true == c] == c) for c in classes]))


def linear_softmax(train, val, test, *, seed: int = 0) -> dict:
    """Standardise on train, choose C on val, score on test (module docstring)."""
    from sklearn.linear_model import LogisticRegression

    (xtr, ytr), (xva, yva), (xte, yte) = train, val, test
    mean, std = xtr.mean(axis=0), xtr.std(axis=0)
    std = np.where(std < 1e-9, 1.0, std)

    def z(x):
        return (x - mean) / std

    best = None
    for c in C_GRID:
        clf = LogisticRegression(C=c, max_iter=2000, random_state=seed).fit(z(xtr), ytr)
        acc = float(np.mean(clf.predict(z(xva)) == yva)) if len(yva) else 0.0
        if best is None or acc > best[0]:
            best = (acc, c, clf)
    _, c, clf = best
    pred = clf.predict(z(xte))
    return {"region_accuracy": float(np.mean(pred == yte)), "region_class_accuracy": mean_diagonal(yte, pred),
            "C": c, "validation_accuracy": best[0], "test_regions": int(len(yte))}


def collect_regions(samples, camera, *, scale: float):
    """Per frame: base arrays and its usable regions ``[(region id, inst20 class)]``."""
    from nyud.baselines.features.windows import region_box

    frames = []
    for s in samples:
        base = frame_base(s, camera, scale=scale)
        regions = []
        for g in range(1, int(base.truth.max()) + 1):
            cls = int(base.truth_class[g])
            mask = base.truth == g
            if cls and region_box(mask) is not None:
                regions.append((g, cls, mask))
        frames.append((base, regions))
    return frames


def run(samples, camera, *, scale: float = 1.0, seed: int = 0, cnn_model: str = "", cnn_epochs: int = 8,
        cnn_max_windows: int = 4000, sift_atoms: int = 64, rows=ROWS) -> dict:
    """All rows of Table 5.3 on ``samples`` (annotated frames); returns a JSON-ready report."""
    from nyud.baselines.features.cnn import OnnxFeatures, SmallCNN, SmallCNNConfig, downsample
    from nyud.baselines.features.regions import structure_features
    from nyud.baselines.features.sift import SiftCodebook, region_descriptors

    t0 = time.perf_counter()
    frames = collect_regions(samples, camera, scale=scale)
    part = split_thirds(len(frames), seed)
    labels = np.array([c for _, regs in frames for _, c, _ in regs], np.int64)
    region_part = np.array([part[i] for i, (_, regs) in enumerate(frames) for _ in regs], np.int64)
    feats: dict[str, np.ndarray] = {}
    rgbd = []
    for base, regs in frames:
        if regs:
            lut = np.zeros(int(base.truth.max()) + 1, np.int64)
            lut[[g for g, _, _ in regs]] = np.arange(1, len(regs) + 1)
            rgbd.append(structure_features(base.rgb, lut[base.truth], base.scene))
    feats["rgbd"] = np.vstack(rgbd).astype(np.float64)
    kinds = {k for _, _, ks, _ in rows for k in ks}
    if "sift" in kinds:
        train_desc = [region_descriptors(b.rgb, b.truth, step=12)[1]
                      for i, (b, _) in enumerate(frames) if part[i] == 0]
        book = SiftCodebook.learn(np.concatenate(train_desc), atoms=sift_atoms, seed=seed)
        bags = []
        for base, regs in frames:
            if regs:
                lut = np.zeros(int(base.truth.max()) + 1, np.int64)
                lut[[g for g, _, _ in regs]] = np.arange(1, len(regs) + 1)
                owner, desc = region_descriptors(base.rgb, lut[base.truth], step=12)
                bags.append(book.pool(owner, desc, len(regs)))
        feats["sift"] = np.vstack(bags).astype(np.float64)
    cnn_report = {}
    for masking in sorted(kinds & set(MASKINGS)):
        size = None if cnn_model else 61
        if cnn_model:
            extractor = OnnxFeatures(cnn_model)
        else:
            wins, ys = [], []
            for i, (base, regs) in enumerate(frames):
                if part[i] != 0:
                    continue
                for _, c, mask in regs:
                    w = region_windows(base.rgb, mask, masking, train=True)
                    wins.append(downsample(w, 61))
                    ys += [c] * len(w)
            x, y = np.concatenate(wins), np.asarray(ys)
            if len(x) > cnn_max_windows:
                keep = np.sort(np.random.default_rng(seed).choice(len(x), cnn_max_windows, replace=False))
                x, y = x[keep], y[keep]
            extractor = SmallCNN(SmallCNNConfig(epochs=cnn_epochs, seed=seed)).fit(x, y)
            cnn_report[masking] = {"training_windows": int(len(x)), "loss_curve": extractor.loss_curve_}
        test_windows = [region_windows(b.rgb, m, masking)[:1] for b, regs in frames for _, _, m in regs]
        stacked = np.concatenate([downsample(w, size) if size else w for w in test_windows])
        feats[masking] = extractor.transform(stacked).astype(np.float64)
    results = {}
    for title, method, ks, with_rgbd in rows:
        parts = [feats[k] for k in ks] + ([feats["rgbd"]] if with_rgbd else [])
        x = np.hstack(parts)
        data = [(x[region_part == p], labels[region_part == p]) for p in (0, 1, 2)]
        results[method] = {"title": title, **linear_softmax(*data, seed=seed)}
    return {"rows": results, "frames": len(frames), "regions": int(len(labels)),
            "regions_per_part": np.bincount(region_part, minlength=3).tolist(),
            "classes": list(INST20), "cnn": cnn_report or ("onnx: " + cnn_model if cnn_model else {}),
            "scale": scale, "seed": seed, "seconds": time.perf_counter() - t0}


def markdown(report: dict, *, reduced: str = "") -> str:
    """The table with the thesis's rows beside ours (never mixed)."""
    from nyud.leaderboard.thesis import thesis_table

    thesis = thesis_table("5.3")
    lines = ["# Table 5.3: region descriptors on ground-truth regions", ""]
    if reduced:
        lines += [f"**Reduced protocol:** {reduced}", ""]
    lines += ["| Features | Accuracy | Conf Matrix Mean Diagonal | C | "
              f"{thesis.label if thesis else 'thesis'}: Accuracy | Mean Diagonal |",
              "|---|---|---|---|---|---|"]
    for row in report["rows"].values():
        tv = [thesis.value(row["title"], c) if thesis else None for c in ("Accuracy", "Conf Matrix Mean Diagonal")]
        lines.append(f"| {row['title']} | {100 * row['region_accuracy']:.1f} | "
                     f"{100 * row['region_class_accuracy']:.1f} | {row['C']:g} | "
                     f"{tv[0].text if tv[0] else '—'} | {tv[1].text if tv[1] else '—'} |")
    lines += ["", f"{report['frames']} frames, {report['regions']} regions (train/val/test "
              f"{'/'.join(map(str, report['regions_per_part']))}); window CNN: "
              + ("the user's ONNX model" if isinstance(report["cnn"], str) else
                 "a small network trained from scratch on the training windows — NOT the thesis's "
                 "ImageNet-pretrained network"), ""]
    return "\n".join(lines) + "\n"


def table_results(report: dict, dataset, *, reduced: str = "") -> list[dict]:
    """One ``nyud.result/1`` record per row (task ``region-classes``, split set ``thirds``) for
    :func:`nyud.leaderboard.records.record_results`: Table 5.3 in the leaderboard."""
    from nyud.leaderboard.records import reported_result

    test_regions = int(report["regions_per_part"][2])
    cnn = ("the user's ONNX model" if isinstance(report["cnn"], str) else
           "small CNN trained from scratch (not the thesis's ImageNet-pretrained network)")
    out = []
    for method, row in report["rows"].items():
        config = {"protocol": f"reduced: {reduced}" if reduced else "full", "C": row["C"],
                  "scale": report["scale"], "seed": report["seed"], "frames": report["frames"],
                  "split": "one random split of the annotated frames in thirds (train/val/test)",
                  "window_cnn": cnn}
        out.append(reported_result(
            task="region-classes", method=method, dataset=dataset, split="test", split_set="thirds",
            metrics={"region_accuracy": row["region_accuracy"],
                     "region_class_accuracy": row["region_class_accuracy"]},
            counts={"regions": test_regions}, fields={"class_set": "inst20", "class_names": list(INST20)},
            config=config))
    return out


def main(argv=None) -> int:
    from nyud.baselines.data import open_split
    from nyud.errors import UserError
    from nyud.io import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", help="NAME@VERSION")
    parser.add_argument("-o", "--output", required=True, help="markdown table (a .json report beside it)")
    parser.add_argument("--store", default=None)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--max-frames", type=int, default=0)
    parser.add_argument("--cnn-model", default="")
    parser.add_argument("--cnn-epochs", type=int, default=8)
    parser.add_argument("--reduced", default="", help="say what the reduced protocol changes")
    parser.add_argument("--record", action="store_true",
                        help="store the rows in the results store (task region-classes)")
    parser.add_argument("--db", default=None, help="results store (default: the leaderboard's)")
    args = parser.parse_args(argv)
    try:
        import os

        from nyud.cli.common import parse_dataset_ref

        ref = parse_dataset_ref(args.dataset)
        root = args.store or os.environ.get("NYUD_HOME", "datasets")
        samples, camera, info = [], None, None
        for split in ("train", "test"):
            part = open_split(root, ref.name, ref.version, split=split)
            camera, info = part.camera, part.info
            samples += [s for s in part if s.annotation is not None]
        if args.max_frames:
            samples = samples[: args.max_frames]
        report = run(samples, camera, scale=args.scale, cnn_model=args.cnn_model,
                     cnn_epochs=args.cnn_epochs)
        results = table_results(report, info, reduced=args.reduced)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    atomic_write_text(args.output, markdown(report, reduced=args.reduced))
    atomic_write_text(str(args.output) + ".json", json.dumps(report, indent=1, default=float) + "\n")
    print(markdown(report, reduced=args.reduced))
    if args.record:
        from nyud.leaderboard.records import record_results

        try:
            ids = record_results(results, db=args.db, datasets=root)
        except UserError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_code
        print(f"recorded {len(ids)} Table 5.3 rows (task region-classes)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

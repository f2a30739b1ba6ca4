"""Write ``bench/data/tree_cut_cases.npz``: real tree-cut problems for ``bench_tree_cut.py``.

A trained global tree-cut model (``nyud baseline fit instance-global-seg-sift ...``, e.g. the
demo's ``$DEMO/models/instance-global-seg-sift.zip``) is applied to test frames of a stored
dataset; per frame the tree, the potentials θ^r, θ^s, θ^p under the learned weights
(eq. 5.7) and the ground-truth overlaps of the coverage loss are stored (arrays only). Frames
may be processed at another resolution and with other UCM levels than the model was trained
with (``--scale``, ``--thresholds``), to reach trees of 200-2,000 regions: the potentials stay
the learned linear functions of the same standardised features.

    .venv/bin/python bench/make_tree_cut_cases.py MODEL.zip --dataset synthetic@1.0.0 \\
        --frames 2 --scale 1.0 --thresholds 0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.baselines.segmentation.global_methods import frame_base
    from nyud.cli.common import store_root
    from nyud.metrics.cub import node_overlaps

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--dataset", default="synthetic@1.0.0")
    ap.add_argument("--store", type=Path, default=None, help="dataset store (default: NYUD_HOME)")
    ap.add_argument("--frames", type=int, default=2, help="test frames, evenly spaced")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--thresholds", default="", help="UCM levels (default: the model's)")
    ap.add_argument("--name", default="", help="case-name prefix (default: the method)")
    ap.add_argument("-o", "--output", type=Path, default=Path(__file__).parent / "data" / "tree_cut_cases.npz")
    args = ap.parse_args(argv)

    model = artifacts.load(args.model)
    changes = {"work_scale": args.scale}
    if args.thresholds:
        changes["ucm_thresholds"] = args.thresholds
    model.config = dataclasses.replace(model.config, **changes)
    name, _, version = args.dataset.partition("@")
    split = open_split(store_root(args), name, version, "test", "default")
    ids = list(split.frame_ids)
    picked = ids[:: max(1, len(ids) // max(1, args.frames))][: args.frames]
    arrays = dict(np.load(args.output, allow_pickle=False)) if args.output.exists() else {}
    prefix = args.name or model.name.removeprefix("instance-global-")
    for k, frame_id in enumerate(picked):
        t0 = time.process_time()
        base = frame_base(split.load(frame_id), split.camera, scale=args.scale)
        tree, raw = model._raw_example(base, "seg")
        problem = model._model().problem(model._to_example(tree, raw), model.w_)
        _, gt_sizes, _, inter, iou = node_overlaps(tree, base.truth)
        key = f"{prefix}-s{args.scale:g}-{k}"
        arrays.update({f"{key}/parent": tree.parent.astype(np.int32),
                       f"{key}/region": problem.region_score.astype(np.float32),
                       f"{key}/classes": problem.class_score.astype(np.float32),
                       f"{key}/edges": problem.edges.astype(np.int32),
                       f"{key}/pair": problem.pair_score.astype(np.float32),
                       f"{key}/gt_sizes": gt_sizes.astype(np.int64),
                       f"{key}/inter": inter.astype(np.int32), f"{key}/iou": iou.astype(np.float32)})
        print(f"{key}: {frame_id} R={tree.num_nodes} E={len(problem.edges)} G={gt_sizes.size} "
              f"({time.process_time() - t0:.1f} CPU s)", flush=True)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.output, **arrays)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

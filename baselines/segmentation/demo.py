"""Chapter 5 in the demo's time budget: train once, write three submissions and their models.

``python -m nyud.baselines.segmentation.demo --dataset NAME@VERSION --train-frames N --models DIR
--submissions DIR`` trains the RGB-D boundary classifier and greedy model on the first ``N``
training frames (a reduced protocol: the full one trains on the whole split,
``nyud baseline fit proposals-greedy-tree ...``), then predicts every test frame once and writes

- ``proposals-greedy-tree`` (tree: the greedy tree from stage 1, Table 5.2),
- ``instance-greedy-rgbd`` (instance: the final greedy segmentation, Table 5.4 / Figure 5.3),
- ``proposals-ucm-rgbd`` (tree: the UCM tree on the same learned boundaries, Table 5.2),

with the trained model of each (the same state; :meth:`GreedyBaseline.from_trained`), ready for
``nyud score``. Per frame the boundary map and oversegmentation are computed once for all three.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from nyud.baselines import artifacts
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.baselines.hierarchy.ucm import ucm_level_altitudes, ucm_tree
from nyud.baselines.interface import FramePrediction
from nyud.baselines.segmentation.methods import (
    GreedyRGBD,
    GreedyRGBDTree,
    SegmentationConfig,
    UCMTree,
    _floats,
    tree_prediction,
)
from nyud.baselines.submission import write_submission


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--split-set", default="default")
    p.add_argument("--train-frames", type=int, default=None)
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--submissions", type=Path, required=True)
    p.add_argument("--root", default=None)
    args = p.parse_args(argv)
    import os

    from threadpoolctl import threadpool_limits

    from nyud.baselines.data import open_split
    from nyud.cli.common import parse_dataset_ref

    ref = parse_dataset_ref(args.dataset)
    root = args.root or os.environ.get("NYUD_HOME", "datasets")
    train = open_split(root, ref.name, ref.version, "train", args.split_set)
    test = open_split(root, ref.name, ref.version, "test", args.split_set)
    if args.train_frames is not None:
        train = dataclasses.replace(train, frame_ids=list(train.frame_ids)[:args.train_frames])
    config = SegmentationConfig()
    t0 = time.perf_counter()
    with threadpool_limits(1):
        tree_model = GreedyRGBDTree(config).train(train)
        seg_model = GreedyRGBD.from_trained(tree_model)
        ucm_model = UCMTree(config)
        ucm_model.set_state({"cue_set": "rgbd", "boundary": tree_model.state()["boundary"]})
        ucm_model.trained_on = tree_model.trained_on
        fit_s = time.perf_counter() - t0
        thresholds = _floats(config.ucm_thresholds, "ucm_thresholds")
        preds = {m.name: {} for m in (tree_model, seg_model, ucm_model)}
        for sample in test:
            _, inputs = tree_model.frame_input(sample, test.camera)
            levels = tree_model.merger_.levels(inputs)
            tree, alt = tree_from_levels(levels[1:], list(range(len(levels) - 1)))
            counts = [int(level.max()) + 1 for level in levels]
            fid = sample.frame.frame_id
            preds[tree_model.name][fid] = tree_prediction(tree, alt, {"regions_per_stage": counts})
            preds[seg_model.name][fid] = FramePrediction(labels=(levels[-1] + 1).astype("uint16"),
                                                         info={"regions_per_stage": counts})
            ut, ua = ucm_tree(inputs.data.prob, thresholds=thresholds)
            preds[ucm_model.name][fid] = tree_prediction(ut, ua, level_altitudes=ucm_level_altitudes(thresholds))
    args.models.mkdir(parents=True, exist_ok=True)
    for model in (tree_model, seg_model, ucm_model):
        artifacts.save(model, args.models / f"{model.name}.zip")
        write_submission(args.submissions / model.name, model, test, preds[model.name])
    print(f"chapter 5 (reduced protocol: RGB-D only, {len(train.frame_ids)} training frames, "
          f"{len(test.frame_ids)} test frames): trained in {fit_s:.0f} s, predicted in "
          f"{time.perf_counter() - t0 - fit_s:.0f} s; training pairs per stage "
          f"{tree_model.merger_.training_pairs_}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

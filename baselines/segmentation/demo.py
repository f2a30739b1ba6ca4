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
``--workers N`` runs the training frames' geometry pass and cues, and every test frame's
prediction, frame-parallel on one local dask cluster (the same results as one worker).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from nyud.baselines import artifacts
from nyud.baselines.hierarchy.greedy import GreedyMerger, tree_of_groups
from nyud.baselines.interface import FramePrediction
from nyud.baselines.segmentation.methods import (
    GreedyRGBD,
    GreedyRGBDTree,
    SegmentationConfig,
    UCMTree,
    learn_ucm_thresholds,
    one_thread,
    trained_methods,
    tree_prediction,
    ucm_prediction,
)
from nyud.baselines.segmentation.pipeline import fit_boundary_classifier, frame_arrays, frame_inputs
from nyud.baselines.submission import write_submission


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--split-set", default="default")
    p.add_argument("--train-frames", type=int, default=None)
    p.add_argument("--workers", type=int, default=1, help="frame-parallel feature extraction (dask)")
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--submissions", type=Path, required=True)
    p.add_argument("--root", default=None)
    args = p.parse_args(argv)
    import os

    from nyud.baselines.data import open_split
    from nyud.cli.common import parse_dataset_ref

    ref = parse_dataset_ref(args.dataset)
    root = args.root or os.environ.get("NYUD_HOME", "datasets")
    train = open_split(root, ref.name, ref.version, "train", args.split_set)
    test = open_split(root, ref.name, ref.version, "test", args.split_set)
    if args.train_frames is not None:
        train = dataclasses.replace(train, frame_ids=list(train.frame_ids)[:args.train_frames])
    config = dataclasses.replace(SegmentationConfig(), workers=args.workers)
    t0, c0 = time.perf_counter(), time.process_time()
    with one_thread(), _frame_pool(args.workers) as pool:
        # one training for the three methods: boundary classifier, greedy stages, UCM levels
        train_arrays = pool.start(_arrays_job, [(train.load, fid, train.camera, config.geometry())
                                                for fid in train.frame_ids])
        # the test frames' geometry pass and cues need no model: queued after the training frames,
        # the workers make them while this process trains (kept on the workers; with one worker
        # each is made when its frame is predicted)
        test_arrays = pool.start(_arrays_job, [(test.load, fid, test.camera, config.geometry())
                                               for fid in test.frame_ids])
        arrays = [a for a in pool.gather(train_arrays) if a.truth is not None]
        boundary = fit_boundary_classifier(arrays, config.boundary("rgbd"))
        frames = [frame_inputs(a, boundary, config.oversegment()) for a in arrays]
        merger = GreedyMerger(config.greedy("rgbd")).fit(frames)
        thresholds = learn_ucm_thresholds([f.data.prob for f in frames], config)
        trained = trained_methods("rgbd", boundary, merger, config, train.info, ucm_thresholds=thresholds)
        models = [trained[name] for name in (GreedyRGBDTree.name, GreedyRGBD.name, UCMTree.name)]
        fit_s = time.perf_counter() - t0
        del arrays, frames
        # every test frame once for the three methods, frame-parallel with --workers
        jobs = [(a, config, boundary, merger, thresholds) for a in test_arrays]
        preds = {m.name: {} for m in models}
        for fid, by_method in zip(test.frame_ids, pool.map(_predict_job, jobs)):
            for name, prediction in by_method.items():
                preds[name][fid] = prediction
    args.models.mkdir(parents=True, exist_ok=True)
    for model in models:
        artifacts.save(model, args.models / f"{model.name}.zip")
        write_submission(args.submissions / model.name, model, test, preds[model.name])
    print(f"chapter 5 (REDUCED protocol: RGB-D only, {len(train.frame_ids)} training frames, "
          f"{len(test.frame_ids)} test frames): trained in {fit_s:.0f} s, predicted in "
          f"{time.perf_counter() - t0 - fit_s:.0f} s wall ({time.process_time() - c0:.0f} CPU s in this "
          f"process, {args.workers} frame worker(s)); training pairs per stage {merger.training_pairs_}; UCM levels (chosen on the "
          f"training frames) {', '.join(f'{t:.3f}' for t in thresholds)}", file=sys.stderr)
    return 0


class _Serial:
    def map(self, fn, jobs):
        return [fn(*job) for job in jobs]

    def start(self, fn, jobs):
        return [_Later(fn, job) for job in jobs]

    def gather(self, handles):
        return [h.result() for h in handles]


@dataclasses.dataclass(frozen=True)
class _Later:
    """A job run when its result is needed (the one-worker path keeps one frame in memory)."""

    fn: object
    job: tuple

    def result(self):
        return self.fn(*self.job)


class _DaskPool:
    """Jobs on one dask client (local workers), results in job order."""

    def __init__(self, client) -> None:
        self.client = client

    def map(self, fn, jobs):
        return self.gather(self.start(fn, jobs))

    def gather(self, futures):
        return self.client.gather(futures)

    def start(self, fn, jobs):
        """Futures of the jobs (a future passed to a later job is its result there)."""
        return [self.client.submit(fn, *job, pure=False) for job in jobs]


@contextmanager
def _frame_pool(workers: int):
    """One pool for the training and the test frames (a local dask cluster starts once)."""
    if workers <= 1:
        yield _Serial()
        return
    from nyud.parallel import dask_client

    with dask_client(workers) as client:
        yield _DaskPool(client)


def _arrays_job(load, frame_id: str, camera, geometry):
    with one_thread():
        return frame_arrays(load(frame_id), camera, cue_set="rgbd", geometry=geometry)


def _predict_job(a, config, boundary, merger, thresholds) -> dict:
    """The three methods' predictions of one test frame (boundary map and leaves made once);
    ``a``: its :class:`FrameArrays` (or a :class:`_Later` making them)."""
    with one_thread():
        a = a.result() if isinstance(a, _Later) else a
        inputs = frame_inputs(a, boundary, config.oversegment())
        groups = merger.groups(inputs)
        tree, alt = tree_of_groups(groups, inputs.leaves, include_leaves=False)
        counts = [int(g.max()) + 1 for g in groups]
        return {GreedyRGBDTree.name: tree_prediction(tree, alt, {"regions_per_stage": counts}),
                GreedyRGBD.name: FramePrediction(labels=(groups[-1][inputs.leaves] + 1).astype("uint16"),
                                                 info={"regions_per_stage": counts}),
                UCMTree.name: ucm_prediction(inputs.data.prob, thresholds, smooth_sigma=config.ucm_smooth_sigma)}


if __name__ == "__main__":
    raise SystemExit(main())

"""``nyud baseline``: list, train and run the registered baselines.

    nyud baseline list
    nyud baseline fit NAME --dataset D@V [--split train] [--split-set default] [--set K=V ...]
        [--segmentation SUBMISSION] -o MODEL
    nyud baseline predict NAME --model MODEL --dataset D@V [--split test] -o SUBMISSION
    nyud baseline info MODEL

``predict`` writes a submission for ``nyud score`` (docs/ARCHITECTURE.md, "Submissions").
Region tasks (support, structure) are predicted on the ground-truth regions of each frame
(``nyud.regions.region_map(labels, instances)``), or with ``--segmentation SUBMISSION`` on an
instance submission's segments (the Segmentation columns of Tables 7.3/7.4; ``fit
--segmentation`` trains on the training frames' segments with transferred labels, as the ECCV'12
code does). ``--cache DIR`` (default ``$NYUD_CACHE``)
shares per-frame features between methods; ``--workers N`` / ``--scheduler ADDRESS`` extract
them on dask first and predict frame-parallel on dask.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "baseline", help="list, train and run baselines (thesis methods)",
        description="List, train (fit) and run (predict) the registered baselines. "
                    "Methods come from the 'nyud.baselines' entry-point group.")
    sub = parser.add_subparsers(dest="baseline_command", metavar="ACTION")
    sub.required = True

    p = sub.add_parser("list", help="list registered baselines", description="List registered baselines.")
    p.add_argument("--verbose", "-v", action="store_true", help="show each method's config defaults")
    p.set_defaults(func=run_list)

    p = sub.add_parser("fit", help="train a baseline on a dataset split",
                       description="Train a baseline and save a versioned model artifact.")
    p.add_argument("name", help="baseline name (see 'nyud baseline list')")
    p.add_argument("--dataset", required=True, help="NAME@VERSION in the dataset store")
    p.add_argument("--split", default="train", help="split part to train on (default: train)")
    p.add_argument("--split-set", default="default", help="named split set (default: default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field (repeatable); a field other than the method's "
                        "execution-only ones (workers, scheduler, verbose) is a reduced/changed "
                        "protocol, recorded in the model and its results (config.protocol)")
    p.add_argument("-o", "--output", type=Path, required=True, help="model artifact to write (.zip)")
    p.add_argument("--segmentation", type=Path, default=None, metavar="SUBMISSION",
                   help="support/structure: train on this instance submission's segments of the "
                        "training frames, the ground truth transferred onto them (the Segmentation "
                        "columns of Tables 7.3/7.4, as the ECCV'12 code trains them)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="use only the first N frames of the split (a reduced protocol; said in the output "
                        "and recorded in the model and its results, config.protocol)")
    _common(p)
    p.set_defaults(func=run_fit)

    p = sub.add_parser("predict", help="run a trained baseline and write a submission",
                       description="Predict every frame of a split and write a submission for 'nyud score'.")
    p.add_argument("name", help="baseline name")
    p.add_argument("--model", type=Path, required=True, help="model artifact from 'nyud baseline fit'")
    p.add_argument("--dataset", required=True, help="NAME@VERSION in the dataset store")
    p.add_argument("--split", default="test", help="split part to predict (default: test)")
    p.add_argument("--split-set", default="default", help="named split set (default: default)")
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="submission folder (or .zip) to write")
    p.add_argument("--diagnostics", type=Path, default=None,
                   help="also write per-frame diagnostics (e.g. LP tightness) to this JSON file")
    p.add_argument("--segmentation", type=Path, default=None, metavar="SUBMISSION",
                   help="region tasks: predict on this instance submission's segments (the "
                        "Segmentation columns of Tables 7.3/7.4) instead of the ground-truth regions")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="predict only the first N frames of the split (a reduced protocol; said in the output)")
    _common(p)
    p.set_defaults(func=run_predict)

    p = sub.add_parser("info", help="show what a model artifact was trained on",
                       description="Print a model artifact's method, config and training dataset.")
    p.add_argument("model", type=Path)
    p.set_defaults(func=run_info)


def _common(p: argparse.ArgumentParser) -> None:
    add_store_argument(p)
    p.add_argument("--cache", type=Path, default=os.environ.get("NYUD_CACHE") or None,
                   help="feature cache folder shared between methods (default: $NYUD_CACHE, none)")
    p.add_argument("--workers", type=int, default=1,
                   help="extract frame features in N local dask processes first (needs --cache)")
    p.add_argument("--scheduler", default=None,
                   help="dask scheduler for feature extraction: 'processes', 'threads' or a "
                        "dask.distributed ADDRESS (needs --cache)")


def run_list(args) -> int:
    import dataclasses

    from nyud.baselines import registry

    for name in registry.available():
        cls = registry.get(name)
        print(f"{name:32s} {cls.task:10s} {cls.summary}")
        if args.verbose:
            for f in dataclasses.fields(cls.Config):
                print(f"    {f.name} = {getattr(cls.Config(), f.name)!r}")
    return 0


def _attach_cache(model, args) -> None:
    from nyud.baselines.support.cache import FeatureCache

    if getattr(args, "cache", None) is not None and hasattr(model, "cache"):
        model.cache = FeatureCache(args.cache)


def _prefetch(model, split, args, segments=None, transfer: bool = False) -> None:
    # only feature-cached (support-family) models extract features ahead; the others predict in parallel
    if (args.workers > 1 or args.scheduler) and callable(getattr(model, "features", None)) and hasattr(model, "cache"):
        from nyud.baselines.parallel import precompute_features

        precompute_features(model, split, workers=args.workers, scheduler=args.scheduler, segments=segments,
                            transfer=transfer)


def _first_frames(split, args, model=None, what: str = "training"):
    """The split, cut to its first ``--frames N`` frames (a reduced protocol) when given; the cut
    is added to ``model.protocol_cuts`` (saved in the artifact, carried into the submission's
    ``config.protocol``: :func:`nyud.baselines.interface.protocol_note`)."""
    n = getattr(args, "frames", None)
    if n is None:
        return split
    if n < 1:
        from nyud.errors import UserError

        raise UserError("--frames must be at least 1", field="--frames", expected=">= 1", got=n)
    import dataclasses
    import sys

    print(f"nyud baseline: REDUCED: the first {min(n, len(split))} of {len(split)} frames of the split",
          file=sys.stderr)
    if model is not None and n < len(split):
        model.protocol_cuts = [*getattr(model, "protocol_cuts", ()),
                               f"{what} on the first {n} of {len(split)} frames of "
                               f"{split.info.split_set}/{split.info.split}"]
    return dataclasses.replace(split, frame_ids=list(split.frame_ids)[:n])


def _segmentation_cut(model, segmentation) -> None:
    """A region-task model on the regions of a reduced/changed segmentation (e.g. ``nyud
    reproduce --set instance-greedy-rgbd:...``) is off its protocol too: the segmentation's note
    becomes one of the model's ``protocol_cuts`` (once: fit's cut is in the artifact predict loads)."""
    from nyud.baselines.interface import REDUCED_PREFIX
    from nyud.baselines.segments import segmentation_protocol

    found = segmentation_protocol(segmentation)
    if found is None:
        return
    method, note = found
    cut = f"regions of {method} [{note.removeprefix(REDUCED_PREFIX)}]"
    if cut not in getattr(model, "protocol_cuts", ()):
        model.protocol_cuts = [*getattr(model, "protocol_cuts", ()), cut]


def run_fit(args) -> int:
    import sys
    import time

    from nyud.baselines import artifacts, registry
    from nyud.baselines.data import open_split
    from nyud.baselines.interface import parse_config

    cls = registry.get(args.name)
    ref = parse_dataset_ref(args.dataset)
    model = cls(parse_config(cls.Config, args.overrides))
    model.protocol_cuts = []
    train = _first_frames(open_split(store_root(args), ref.name, ref.version, args.split, args.split_set), args,
                          model, "trained")
    _attach_cache(model, args)
    t0 = time.perf_counter()
    if args.segmentation is not None:
        from nyud.baselines.segments import read_segments
        from nyud.errors import UserError

        if not hasattr(model, "train_segments"):
            raise UserError("--segmentation trains region-task baselines only", field="--segmentation",
                            expected="a support or structure baseline", got=cls.name)
        model.train_segments = read_segments(args.segmentation, train.frame_ids)
        model.region_source = "segmentation"
        _segmentation_cut(model, args.segmentation)
        _prefetch(model, train, args, segments=model.train_segments, transfer=True)
    else:
        _prefetch(model, train, args)
    if hasattr(model, "training_report_path"):  # a method that reports its training as it goes
        model.training_report_path = Path(args.output).with_suffix(".training.json")
    if hasattr(model, "checkpoint_dir"):  # a method that can continue a stopped training
        model.checkpoint_dir = Path(args.output).with_suffix(".checkpoint")
    model.train(train)
    artifacts.save(model, args.output)
    if getattr(model, "checkpoint_dir", None) is not None:  # the model holds what they were for
        import shutil

        shutil.rmtree(model.checkpoint_dir, ignore_errors=True)
    from nyud.baselines.interface import protocol_note

    if (note := protocol_note(model)) is not None:
        print(f"nyud baseline: {cls.name}: {note} (recorded in the model and in its results)", file=sys.stderr)
    print(f"nyud baseline: trained {cls.name} on {train.info.ref} {args.split_set}/{args.split} "
          f"({len(train)} frames, {time.perf_counter() - t0:.1f} s) -> {args.output}", file=sys.stderr)
    return 0


def run_predict(args) -> int:
    import sys
    import time

    from nyud.baselines import artifacts, registry
    from nyud.baselines.data import open_split
    from nyud.baselines.submission import predict_split, write_diagnostics, write_submission

    cls = registry.get(args.name)
    model = artifacts.load(args.model, expected=cls)
    _attach_cache(model, args)
    ref = parse_dataset_ref(args.dataset)
    split = _first_frames(open_split(store_root(args), ref.name, ref.version, args.split, args.split_set), args,
                          model, "predicted")
    t0 = time.perf_counter()
    segments = None
    if args.segmentation is not None:
        from nyud.baselines.segments import read_segments

        segments = read_segments(args.segmentation, split.frame_ids)
        from nyud.metrics.tasks import get_task

        if get_task(model.task).region_task:   # its predictions are on these regions
            _segmentation_cut(model, args.segmentation)
        if hasattr(model, "region_source"):
            model.region_source = "segmentation"
            _prefetch(model, split, args, segments=segments)
    else:
        _prefetch(model, split, args)
    predictions = predict_split(model, split, segments=segments, workers=args.workers, scheduler=args.scheduler)
    summary = write_submission(args.output, model, split, predictions, segments=segments,
                               segmentation=str(args.segmentation) if args.segmentation else None)
    if args.diagnostics:
        write_diagnostics(args.diagnostics, predictions)
    extra = ""
    if "lp_tight_fraction" in summary:
        extra = f"; LP relaxation tight in {summary['lp_tight_frames']}/{summary['frames']} frames"
    print(f"nyud baseline: {cls.name} predicted {len(predictions)} frames of {split.info.ref} "
          f"{args.split_set}/{args.split} in {time.perf_counter() - t0:.1f} s{extra} -> {args.output}",
          file=sys.stderr)
    return 0


def run_info(args) -> int:
    import json

    from nyud.baselines import artifacts

    print(json.dumps(artifacts.read_meta(args.model), indent=2, sort_keys=True))
    return 0

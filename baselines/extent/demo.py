"""Chapter 8's five CCRF-pipeline baselines in one pass: one plane forest, one completion per frame.

    python -m nyud.baselines.extent.demo --dataset NAME@VERSION [--split-set S] [--set KEY=VALUE ...]
        --models DIR --submissions DIR

``completion-visible``, ``completion-support-extrusion``, ``completion-ccrf``,
``completion-support-scores`` and ``extent-ccrf-planes`` (:mod:`nyud.baselines.extent.methods`) share their trained part, the
random forest that classifies planes (section 8.2.2, ``_ExtentPipeline.fit``), and their per-frame
work, :func:`~nyud.baselines.extent.completion.complete_frame`: the completion methods
read its ``visible`` / ``extrusion`` / ``completed`` occupancy or its ``extrusion_scores`` map and ``extent-ccrf-planes`` projects
its completed surfaces into the image (:func:`~nyud.baselines.extent.methods.image_support_extent`).
Run one by one (``nyud baseline fit`` + ``predict`` per method) the same forest is trained five
times and every test frame is completed five times. This driver trains it once (the forest is
deterministic: ``random_state=seed``), completes each test frame once, and writes each method's
model artifact and submission with the same classes, state and writers as ``nyud baseline
fit/predict``, so the files are those five separate runs would write. Scoring stays ``nyud score``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: the methods that share the plane forest and the per-frame completion
SHARED_METHODS = ("completion-visible", "completion-support-extrusion", "completion-ccrf",
                  "completion-support-scores", "extent-ccrf-planes")


def fit_shared(train, overrides=()) -> dict:
    """Every :data:`SHARED_METHODS` model, from one fit of the first (the others get its state)."""
    from nyud.baselines import registry
    from nyud.baselines.interface import parse_config

    models = {}
    for name in SHARED_METHODS:
        cls = registry.get(name)
        model = cls(parse_config(cls.Config, list(overrides)))
        if not models:
            model.train(train)
        else:
            first = next(iter(models.values()))
            model.set_state(first.state())
            model.trained_on = first.trained_on
        models[name] = model
    return models


def predict_shared(models: dict, frame, camera) -> dict:
    """Each model's :class:`~nyud.baselines.interface.FramePrediction` of one frame from one
    ``complete_frame`` (what each model's own ``predict`` computes)."""
    import numpy as np

    from nyud.baselines.extent.completion import complete_frame
    from nyud.baselines.extent.methods import _info, image_support_extent
    from nyud.baselines.geometry.pointcloud import frame_depth
    from nyud.baselines.geometry.scene import analyse_frame
    from nyud.baselines.interface import FramePrediction

    model = models[SHARED_METHODS[0]]
    geometry = analyse_frame(frame, camera)
    # as _ExtentPipeline._complete (tests/test_extent_demo_driver.py checks that they agree)
    result = complete_frame(frame_depth(frame), camera.rgb, geometry, model._classify, model.config.pipeline(),
                            internal_probability=model._internal_probability)
    info = _info(result)
    out = {"completion-visible": FramePrediction(occupancy=result.visible, info=info),
           "completion-support-extrusion": FramePrediction(occupancy=result.extrusion, info=info),
           "completion-ccrf": FramePrediction(occupancy=result.completed, info=info),
           "completion-support-scores": FramePrediction(scores=result.extrusion_scores, info=info)}
    mask = image_support_extent(result, geometry.alignment.rotation, geometry.floor_height, camera.rgb,
                                geometry.valid.shape)
    out["extent-ccrf-planes"] = FramePrediction(labels=mask.astype(np.uint16),
                                                info={**info, "extent_pixels": int(mask.sum())})
    return {name: out[name] for name in models}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True, help="NAME@VERSION in the dataset store")
    p.add_argument("--split-set", default="default")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="config override of the five methods (e.g. train_frames=1)")
    p.add_argument("--models", type=Path, required=True, help="folder for <method>.zip")
    p.add_argument("--submissions", type=Path, required=True, help="folder for <method>/")
    p.add_argument("--store", default=None, help="dataset store root (default: $NYUD_HOME or ./datasets)")
    args = p.parse_args(argv)

    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.baselines.submission import write_submission
    from nyud.cli.common import default_store_root, parse_dataset_ref

    ref = parse_dataset_ref(args.dataset)
    root = args.store or default_store_root()
    train = open_split(root, ref.name, ref.version, "train", args.split_set)
    test = open_split(root, ref.name, ref.version, "test", args.split_set)
    t0 = time.process_time()
    models = fit_shared(train, args.overrides)
    fit_s = time.process_time() - t0
    t0 = time.process_time()
    predictions: dict[str, dict] = {name: {} for name in models}
    for sample in test:
        for name, prediction in predict_shared(models, sample.frame, test.camera).items():
            predictions[name][sample.frame.frame_id] = prediction
    predict_s = time.process_time() - t0
    args.models.mkdir(parents=True, exist_ok=True)
    for name, model in models.items():
        artifacts.save(model, args.models / f"{name}.zip")
        write_submission(args.submissions / name, model, test, predictions[name])
    print(f"chapter 8: {', '.join(models)}: one plane forest ({fit_s:.1f} CPU s) on {train.info.ref} "
          f"{args.split_set}/train, {len(test)} test frames completed once each ({predict_s:.1f} CPU s)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

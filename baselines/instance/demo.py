"""Chapter 6's methods trained once and run on a split: models, submissions, timings.

``python -m nyud.baselines.instance.demo --dataset NAME@VERSION --models DIR --submissions DIR
[--set KEY=VALUE ...] [--pixel-set KEY=VALUE ...] [--methods a,b] [--workers N]``

The superpixel methods share their parts, so they are trained once: one
:class:`~nyud.baselines.instance.methods.ExemplarJointUAP` (stage 1, stage 2 over SLIC
superpixels with ``τ`` chosen on the held-out training frames, the exemplar pruner, the U+A+P
scale factors), from whose state ``instance-exemplar-subselection``, ``-two-stage``,
``-superpixels[-input]`` and ``-joint-ua`` (whose scale factor is chosen again, on the same
held-out frames, without the pairwise term) are made. The pixel methods train their own stage 2
(pixel sites; ``--pixel-set`` overrides only theirs, e.g. a smaller ``work_scale``). Every test
frame's exemplar tree is computed once and used by every method (frame-parallel on dask with
``--workers``; identical results). Each method's trained model is saved
(``DIR/<method>.zip``, loadable by ``nyud baseline predict``) and its submission written for
``nyud score``; per-frame diagnostics go to ``--diagnostics DIR/<method>.diagnostics.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

SUPERPIXEL_METHODS = ("instance-exemplar-subselection", "instance-exemplar-superpixels-input",
                      "instance-exemplar-superpixels", "instance-exemplar-two-stage",
                      "instance-exemplar-joint-ua", "instance-exemplar-joint-uap")
PIXEL_METHODS = ("instance-exemplar-pixels-input", "instance-exemplar-pixels")


def _shared(cls, trained, config=None):
    """A ``cls`` model with ``trained``'s parts; its config keeps only ``cls.Config``'s fields, so
    that the saved artifact loads with ``nyud baseline predict``."""
    config = config or trained.config
    model = cls(cls.Config(**{f.name: getattr(config, f.name) for f in dataclasses.fields(cls.Config)}))
    model.set_state(trained.state())
    model.trained_on = trained.trained_on
    return model


def _predict_job(models: dict, load, frame_id: str, camera) -> dict:
    """Every method's prediction of one frame; one exemplar tree per working resolution."""
    from nyud.baselines.geometry.work_scale import resize_nearest
    from nyud.regions import region_map

    sample = load(frame_id)
    truth_full = None
    if sample.annotation is not None:
        truth_full, _ = region_map(sample.annotation.labels, sample.annotation.instances)
    out, frames = {}, {}
    for name, model in models.items():
        key = (model.config.work_scale, id(model.boundary_.model_))  # shared state: one tree
        t0 = time.process_time()
        if key not in frames:
            frames[key] = model._frame(sample.frame, camera)
        ef = frames[key]
        truth = None if truth_full is None else resize_nearest(np.asarray(truth_full, np.int64), ef.rgb.shape[:2])
        pred = model.predict_exemplar_frame(ef, truth if getattr(model, "uses_ground_truth", False) else None)
        pred.info["cpu_seconds"] = time.process_time() - t0  # the first method also pays for the tree
        out[name] = pred
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--split-set", default="default")
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--submissions", type=Path, required=True)
    p.add_argument("--diagnostics", type=Path, default=None, help="folder for <method>.diagnostics.json")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--pixel-set", dest="pixel_overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--methods", default=",".join(SUPERPIXEL_METHODS + PIXEL_METHODS))
    p.add_argument("--test-frames", type=int, default=0, help="predict only the first N test frames (0: all)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--root", default=None)
    args = p.parse_args(argv)
    import os

    from threadpoolctl import threadpool_limits

    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.baselines.hierarchy.pipeline import map_frames
    from nyud.baselines.instance import methods as m
    from nyud.baselines.interface import parse_config
    from nyud.baselines.submission import write_diagnostics, write_submission
    from nyud.cli.common import parse_dataset_ref

    wanted = [s for s in args.methods.split(",") if s]
    ref = parse_dataset_ref(args.dataset)
    root = args.root or os.environ.get("NYUD_HOME", "datasets")
    train = open_split(root, ref.name, ref.version, "train", args.split_set)
    test = open_split(root, ref.name, ref.version, "test", args.split_set)
    if args.test_frames:
        test = dataclasses.replace(test, frame_ids=list(test.frame_ids)[: args.test_frames])
    config = parse_config(m.JointConfig, [*args.overrides, f"workers={args.workers}"])
    by_name = {cls.name: cls for cls in (m.ExemplarSubselection, m.ExemplarTwoStage, m.ExemplarSuperpixels,
                                          m.ExemplarSuperpixelsInput, m.ExemplarPixels, m.ExemplarPixelsInput,
                                          m.ExemplarJointUA, m.ExemplarJointUAP)}
    models, report = {}, {}
    with threadpool_limits(1):
        if any(n in SUPERPIXEL_METHODS for n in wanted):
            t0 = time.process_time()
            uap = m.ExemplarJointUAP(config)
            uap.keep_joint_inputs = True  # the U+A search below reuses the held-out frames' inputs
            frames = uap._prepare(train)
            _, val = uap.fit_frames(frames)
            uap.trained_on = train.info
            report["superpixel training CPU s"] = round(time.process_time() - t0, 1)
            for name in wanted:
                if name == "instance-exemplar-joint-uap":
                    models[name] = uap
                elif name == "instance-exemplar-joint-ua":
                    ua = _shared(m.ExemplarJointUA, uap)
                    ua.choose_scales(val)
                    models[name] = ua
                elif name in SUPERPIXEL_METHODS:
                    models[name] = _shared(by_name[name], uap)
            report.update({k: uap.report_.get(k) for k in ("tau", "tau_validation_weighted_coverage", "exemplar_scale",
                                                          "pairwise_scale", "scale_validation_weighted_coverage",
                                                          "gap", "assignment_gap", "validation_frames",
                                                          "pruning_labels_removed", "pruning_coverage_before",
                                                          "pruning_coverage_after")})
        if any(n in PIXEL_METHODS for n in wanted):
            t0 = time.process_time()
            known = {f.name for f in dataclasses.fields(m.TwoStageConfig)}
            shared = [kv for kv in args.overrides if kv.split("=", 1)[0] in known]  # no joint-only keys
            pcfg = parse_config(m.TwoStageConfig, [*shared, *args.pixel_overrides, f"workers={args.workers}"])
            pix = m.ExemplarPixels(pcfg).train(train)
            report["pixel training CPU s"] = round(time.process_time() - t0, 1)
            report["pixel tau"] = pix.tau_
            for name in wanted:
                if name in PIXEL_METHODS:
                    models[name] = pix if name == pix.name else _shared(by_name[name], pix)
        t0 = time.perf_counter()
        jobs = [(models, test.load, fid, test.camera) for fid in test.frame_ids]
        done = map_frames(_predict_job, jobs, workers=args.workers, desc="chapter 6: predict")
    args.models.mkdir(parents=True, exist_ok=True)
    for name in wanted:
        model = models[name]
        preds = {fid: d[name] for fid, d in zip(test.frame_ids, done)}
        artifacts.save(model, args.models / f"{name}.zip")
        write_submission(args.submissions / name, model, test, preds)
        if args.diagnostics is not None:
            write_diagnostics(args.diagnostics / f"{name}.diagnostics.json", preds)
        cpu = sorted(p.info["cpu_seconds"] for p in preds.values())
        report[f"{name} predict CPU s (median)"] = round(float(np.median(cpu)), 2)
    for k, v in report.items():
        print(f"chapter 6: {k}: {v}", file=sys.stderr)
    print(f"chapter 6: predicted {len(test.frame_ids)} test frames in {time.perf_counter() - t0:.0f} s wall",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

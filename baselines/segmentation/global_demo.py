"""Global tree cutting (chapter 5) in the demo's time budget: several methods, one process.

``python -m nyud.baselines.segmentation.global_demo --dataset NAME@VERSION --methods A,B,C
--set KEY=VALUE ... --models DIR --submissions DIR [--diagnostics DIR]`` trains each method with
the same ``--set`` overrides (as ``nyud baseline fit NAME --set ...`` would), saves its model
(``DIR/NAME.zip``), predicts every test frame and writes the submission (``DIR/NAME``, ready for
``nyud score``) and its diagnostics (``NAME.diagnostics.json``).

The methods share one :class:`~nyud.baselines.segmentation.global_methods.SharedWork` memo: per
frame the geometry pass and boundary cues, the boundary classifier, the window CNN (the CNN
methods) or SIFT codebook, every tree with its region / pairwise / RGB-D features, the semantic
features and the surrogate targets are computed once for all methods that would compute them
identically (same frames, same settings, the same trained parts). Each model, its training
(slack weight chosen on validation, BCFW) and its predictions are exactly those of its own
``nyud baseline fit`` / ``predict`` run with the same settings.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--split-set", default="default")
    p.add_argument("--methods", required=True, help="comma-separated instance-global-* names")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--submissions", type=Path, required=True)
    p.add_argument("--diagnostics", type=Path, default=None)
    p.add_argument("--root", default=None)
    args = p.parse_args(argv)

    import os

    from nyud.baselines import artifacts, registry
    from nyud.baselines.data import open_split
    from nyud.baselines.interface import parse_config
    from nyud.baselines.segmentation.global_methods import GlobalTreeCut, SharedWork
    from nyud.baselines.submission import predict_split, write_diagnostics, write_submission
    from nyud.cli.common import parse_dataset_ref
    from nyud.errors import UserError

    try:
        ref = parse_dataset_ref(args.dataset)
        root = args.root or os.environ.get("NYUD_HOME", "datasets")
        train = open_split(root, ref.name, ref.version, "train", args.split_set)
        test = open_split(root, ref.name, ref.version, "test", args.split_set)
        names = [m.strip() for m in args.methods.split(",") if m.strip()]
        classes = [registry.get(name) for name in names]
        for cls in classes:
            if not issubclass(cls, GlobalTreeCut):
                raise UserError("not a global tree-cut method", field="--methods",
                                expected="instance-global-*", got=cls.name)
        shared = SharedWork()
        models = []
        for cls in classes:
            model = cls(parse_config(cls.Config, args.overrides))
            if model.uses_ground_truth:
                raise UserError("GT-SEG trees read the test ground truth: run it with nyud baseline",
                                field="--methods", expected="SEG-tree methods", got=cls.name)
            model.shared = shared
            models.append(model)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    args.models.mkdir(parents=True, exist_ok=True)
    for model in models:
        t0, c0 = time.perf_counter(), time.process_time()
        model.train(train)
        artifacts.save(model, args.models / f"{model.name}.zip")
        fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        predictions = predict_split(model, test)
        write_submission(args.submissions / model.name, model, test, predictions)
        if args.diagnostics is not None:
            write_diagnostics(args.diagnostics / f"{model.name}.diagnostics.json", predictions)
        bcfw = model.report_["bcfw"]
        print(f"{model.name}: trained on {len(train)} frames ({model.report_['train_frames']} used) in "
              f"{fit_s:.1f} s ({fit_cpu:.1f} CPU s in this process), C = {model.c_:g}, BCFW "
              f"{bcfw['passes']} passes, gap {bcfw['gap']:.3g} ({bcfw['status']}, "
              f"{bcfw['inexact_oracles']} inexact oracles); predicted {len(predictions)} test frames "
              f"in {time.perf_counter() - t0 - fit_s:.1f} s", file=sys.stderr)
    print(f"shared work: {shared.misses} steps computed, {shared.hits} reused", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

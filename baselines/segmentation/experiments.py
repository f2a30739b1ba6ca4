"""Chapter 5's experiments on a stored dataset: boundaries, leaves, Table 5.2, Figures 5.3 and 5.4.

``python -m nyud.baselines.segmentation.experiments --dataset NAME@VERSION -o DIR`` trains, per
feature set (RGB, depth, RGB-D), the boundary classifier and the greedy model on the train split
and measures on the test split:

- boundary precision / recall / F at a 2-pixel tolerance (ODS; matching in
  :mod:`nyud.baselines.features.boundaries`);
- the initial oversegmentation: regions per image, the leaves' CUB and the share of leaves
  spanning two instances;
- Table 5.2: weighted CUB and regions per image (mean ± std) of the greedy trees (from stage 1,
  as proposals), the UCM tree on the learned RGB-D boundaries, the biased tree (oracle) and the
  height-1 ground-truth tree;
- Figure 5.3: weighted / unweighted coverage of the final greedy segmentation per feature set;
- Figure 5.4: CUB per merging stage (full tree including the superpixels), with region counts.

It computes exactly what the registered methods (:mod:`.methods`) compute, with the same
configuration (:class:`~.methods.SegmentationConfig`), and writes ``DIR/chapter5.json`` and
``DIR/chapter5.md``. ``--train-frames`` / ``--test-frames`` / ``--feature-sets`` run a reduced
protocol, which the outputs then state. ``--submissions DIR`` also writes the submission of
every method trained (one training per feature set serves all of that set's methods), for
``nyud score --record`` (the leaderboard's ``tree`` and ``instance`` results).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from nyud.baselines.features.boundaries import BoundaryCounts, boundary_prf
from nyud.baselines.hierarchy.biased import biased_tree, ground_truth_tree
from nyud.baselines.hierarchy.greedy import GreedyMerger, tree_of_groups
from nyud.baselines.hierarchy.ucm import (
    mean_boundary_hierarchy,
    smoothed_boundary,
    ucm_level_altitudes,
    ucm_tree,
)
from nyud.baselines.interface import FramePrediction
from nyud.baselines.segmentation.evaluate import leaf_quality, mean_std, score_tree
from nyud.baselines.segmentation.methods import (
    GREEDY_METHODS,
    BiasedUCMTree,
    GroundTruthTree,
    SegmentationConfig,
    UCMTree,
    learn_ucm_thresholds,
    one_thread,
    trained_methods,
    tree_prediction,
)
from nyud.baselines.segmentation.pipeline import (
    fit_boundary_classifier,
    frame_inputs,
    gt_boundary,
    split_arrays,
)
from nyud.metrics.coverage import coverage_scores

#: thesis numbers (reported in the thesis; never mixed with ours)
THESIS_TABLE_5_2 = {
    "Hoiem et al. [17] (RGB)": (50.7, "117.7 ± 36.7"),
    "Zhile and Shakhnarovich [34] (RGB)": (50.7, "102.4 ± 56.4"),
    "Isola et al. (RGB)": (48.8, "368.4 ± 173.6"),
    "Tree from Greedy Tree Inference (RGB+D)": (64.1, "210.0 ± 106.0"),
    "Gupta et al. [15] (RGB+D)": (70.2, "195.8 ± 88.5"),
}
THESIS_FIGURE_5_3 = {"rgbd": {"weighted_coverage": 61.2, "unweighted_coverage": 47.3}}


def _subset(split, n: int | None):
    if n is None or n >= len(split.frame_ids):
        return split
    import dataclasses

    return dataclasses.replace(split, frame_ids=list(split.frame_ids)[:n])


def run(dataset: str, out: Path, *, config: SegmentationConfig, split_set: str = "default",
        train_frames: int | None = None, test_frames: int | None = None,
        feature_sets: tuple[str, ...] = ("rgb", "depth", "rgbd"), root: str | None = None,
        oracles: bool = True, submissions: Path | None = None) -> dict:
    from nyud.baselines.data import open_split
    from nyud.cli.common import parse_dataset_ref

    ref = parse_dataset_ref(dataset)
    store_root = root
    if store_root is None:
        import os

        store_root = os.environ.get("NYUD_HOME", "datasets")
    train = _subset(open_split(store_root, ref.name, ref.version, "train", split_set), train_frames)
    test = _subset(open_split(store_root, ref.name, ref.version, "test", split_set), test_frames)
    reduced = (train_frames is not None or test_frames is not None
               or set(feature_sets) != {"rgb", "depth", "rgbd"})
    report: dict = {"dataset": dataset, "split_set": split_set, "train_frames": len(train.frame_ids),
                    "test_frames": len(test.frame_ids), "protocol": "reduced" if reduced else "full",
                    "config": {k: getattr(config, k) for k in config.__dataclass_fields__}, "feature_sets": {}}
    for fs in feature_sets:
        t0 = time.perf_counter()
        tr = split_arrays(train, cue_set=fs, geometry=config.geometry(), workers=config.workers,
                          scheduler=config.scheduler, annotated_only=True)
        te = split_arrays(test, cue_set=fs, geometry=config.geometry(), workers=config.workers,
                          scheduler=config.scheduler, annotated_only=True)
        boundary = fit_boundary_classifier(tr, config.boundary(fs))
        train_inputs = [frame_inputs(a, boundary, config.oversegment()) for a in tr]
        merger = GreedyMerger(config.greedy(fs)).fit(train_inputs)
        # UCM levels on the training frames only (never on test)
        thresholds = learn_ucm_thresholds([f.data.prob for f in train_inputs], config) if (
            fs == "rgbd" and oracles) else ()
        base = config.biased_base_threshold if config.biased_base_threshold >= 0 else min(thresholds or (0.0,))
        fit_seconds = time.perf_counter() - t0
        methods = trained_methods(fs, boundary, merger, config, train.info,
                                  ucm_thresholds=thresholds if thresholds else None)
        tree_name, seg_name = (cls.name for cls in GREEDY_METHODS[fs])
        preds: dict[str, dict] = {name: {} for name in methods}
        counts: BoundaryCounts | None = None
        rows = {"greedy_tree": [], "full_tree": [], "leaves": [], "final": [], "ucm": [], "biased": [], "gt": []}
        timing = {"inputs": [], "greedy": [], "ucm": []}
        for a in te:
            c0 = time.process_time()
            inputs = frame_inputs(a, boundary, config.oversegment())
            timing["inputs"].append(time.process_time() - c0)
            edge, usable = gt_boundary(a.truth)
            c = boundary_prf(inputs.data.prob, edge, tolerance=2.0, usable=usable)
            counts = c if counts is None else counts + c
            c0 = time.process_time()
            groups = merger.groups(inputs)
            prop, prop_alt = tree_of_groups(groups, inputs.leaves, include_leaves=False)
            timing["greedy"].append(time.process_time() - c0)
            levels = [g[inputs.leaves] for g in groups]
            # Figure 5.4: per stage, the best coverage any grouping of that stage's regions
            # reaches (the oracle bound, which may merge across occlusion boundaries, as the
            # thesis's) and the coverage of the stage's segmentation itself
            bounds = [leaf_quality(level, a.truth)["leaf_cub"] for level in levels]
            covs = [coverage_scores(level + 1, a.truth).weighted for level in levels]
            rows["full_tree"].append({"cub_by_stage": bounds, "weighted_coverage_by_stage": covs,
                                      "regions_by_stage": [int(level.max()) + 1 for level in levels]})
            rows["greedy_tree"].append(score_tree(prop, a.truth))
            n_regions = [int(g.max()) + 1 for g in groups]
            preds[tree_name][a.frame_id] = tree_prediction(prop, prop_alt, {"regions_per_stage": n_regions})
            preds[seg_name][a.frame_id] = FramePrediction(labels=(levels[-1] + 1).astype(np.uint16),
                                                          info={"regions_per_stage": n_regions})
            rows["leaves"].append(leaf_quality(levels[0], a.truth))
            cov = coverage_scores(levels[-1] + 1, a.truth)
            rows["final"].append({"weighted_coverage": cov.weighted, "unweighted_coverage": cov.unweighted,
                                  "regions": int(levels[-1].max()) + 1})
            if fs == "rgbd" and oracles:
                c0 = time.process_time()
                ucm_map = smoothed_boundary(inputs.data.prob, config.ucm_smooth_sigma)
                hierarchy = mean_boundary_hierarchy(ucm_map)
                ut, ua = ucm_tree(ucm_map, thresholds=thresholds, hierarchy=hierarchy)
                timing["ucm"].append(time.process_time() - c0)
                level_alt = ucm_level_altitudes(thresholds)
                rows["ucm"].append(score_tree(ut, a.truth))
                preds[UCMTree.name][a.frame_id] = tree_prediction(ut, ua, level_altitudes=level_alt)
                bt, ba = biased_tree(ucm_map, a.truth, base_threshold=base,
                                     thresholds=thresholds, coarse_thresholds=thresholds, hierarchy=hierarchy)
                rows["biased"].append(score_tree(bt, a.truth))
                preds[BiasedUCMTree.name][a.frame_id] = tree_prediction(bt, ba)
                gt, ga = ground_truth_tree(a.truth)
                rows["gt"].append(score_tree(gt, a.truth))
                preds[GroundTruthTree.name][a.frame_id] = tree_prediction(gt, ga)
        summary = {"fit_seconds": fit_seconds, "training_pairs": merger.training_pairs_,
                   "ucm_thresholds": list(thresholds),
                   "cpu_seconds_per_frame": {k: float(np.median(v)) if v else None for k, v in timing.items()},
                   "boundary": counts.summary() if counts is not None else None}
        for key, values in rows.items():
            if not values:
                continue
            agg = {}
            for metric in values[0]:
                if isinstance(values[0][metric], list):
                    agg[metric] = np.mean(np.array([v[metric] for v in values], float), axis=0).tolist()
                else:
                    m, s = mean_std(v[metric] for v in values)
                    agg[metric] = {"mean": m, "std": s}
            summary[key] = agg
        report["feature_sets"][fs] = summary
        if submissions is not None:
            import dataclasses

            from nyud.baselines.submission import write_submission

            predicted = dataclasses.replace(test, frame_ids=[a.frame_id for a in te])
            for name, model in methods.items():
                write_submission(submissions / name, model, predicted, preds[name])
            summary["submissions"] = sorted(methods)
        print(f"chapter5: {fs} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        # written after every feature set, so a long run leaves its finished part behind
        out.mkdir(parents=True, exist_ok=True)
        (out / "chapter5.json").write_text(json.dumps(report, indent=1) + "\n")
        (out / "chapter5.md").write_text(markdown(report))
    return report


def _pct(x) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"


def markdown(report: dict) -> str:
    fs = report["feature_sets"]
    lines = [f"# Chapter 5 segmentation trees on {report['dataset']} ({report['protocol']} protocol: "
             f"{report['train_frames']} train / {report['test_frames']} test frames; feature sets done: "
             f"{', '.join(fs)})", ""]
    lines += ["## Learned boundaries (test split, 2-px tolerance match, ODS)", "",
              "| cue set | precision | recall | F | threshold |", "|---|---|---|---|---|"]
    for name, s in fs.items():
        b = s.get("boundary")
        if b:
            lines.append(f"| {name} | {_pct(b['precision'])} | {_pct(b['recall'])} | {_pct(b['f'])} | {b['threshold']:.2f} |")
    lines += ["", "## Initial oversegmentation (test split)", "",
              "| feature set | regions / image | leaves' weighted CUB | leaves spanning two instances |",
              "|---|---|---|---|"]
    for name, s in fs.items():
        lv = s["leaves"]
        lines.append(f"| {name} | {lv['leaves']['mean']:.0f} ± {lv['leaves']['std']:.0f} | "
                     f"{_pct(lv['leaf_cub']['mean'])} | {_pct(lv['spanning_two']['mean'])} % |")
    lines += ["", "## Table 5.2 (ours; weighted CUB, complete cuts)", "",
              "| input | method (nyud name) | weighted CUB | regions / image |", "|---|---|---|---|"]
    names = {"rgb": ("RGB", "greedy tree, RGB features (`proposals-hoiem`)"),
             "depth": ("D", "greedy tree, depth features (`proposals-greedy-tree-depth`)"),
             "rgbd": ("RGB+D", "greedy tree, RGB-D features (`proposals-greedy-tree`)")}
    for name, s in fs.items():
        g = s["greedy_tree"]
        lines.append(f"| {names[name][0]} | {names[name][1]} | {_pct(g['weighted_cub']['mean'])} | "
                     f"{g['num_regions']['mean']:.1f} ± {g['num_regions']['std']:.1f} |")
    if "rgbd" in fs and "ucm" in fs["rgbd"]:
        for key, label in (("ucm", "UCM tree on our RGB-D boundaries (`proposals-ucm-rgbd`)"),
                           ("biased", "biased UCM tree, oracle (`proposals-biased-ucm-rgbd`)"),
                           ("gt", "height-1 ground-truth tree, oracle (`proposals-gt-height1`)")):
            g = fs["rgbd"][key]
            lines.append(f"| RGB+D | {label} | {_pct(g['weighted_cub']['mean'])} | "
                         f"{g['num_regions']['mean']:.1f} ± {g['num_regions']['std']:.1f} |")
    lines += ["", "Reported in the thesis (NYU Depth V2, not comparable with synthetic data):", "",
              "| method | weighted CUB | regions / image |", "|---|---|---|"]
    lines += [f"| {k} | {v[0]} | {v[1]} |" for k, v in THESIS_TABLE_5_2.items()]
    lines += ["", "## Figure 5.3: final greedy segmentation (coverage)", "",
              "| features | weighted | unweighted | regions / image | reported in the thesis (w / u) |",
              "|---|---|---|---|---|"]
    for name, s in fs.items():
        f = s["final"]
        th = THESIS_FIGURE_5_3.get(name)
        thesis = f"{th['weighted_coverage']} / {th['unweighted_coverage']}" if th else "—"
        lines.append(f"| {name} | {_pct(f['weighted_coverage']['mean'])} | {_pct(f['unweighted_coverage']['mean'])} | "
                     f"{f['regions']['mean']:.1f} | {thesis} |")
    lines += ["", "## Figure 5.4: after each merging stage (stage 0 = the initial superpixels)", "",
              "Per stage: the best weighted coverage any grouping of that stage's regions reaches (the upper "
              "bound; it may merge across occlusion boundaries, as the thesis's does) / the weighted coverage "
              "of the stage's segmentation / regions per image.", "",
              "| features | " + " | ".join(f"stage {i}" for i in range(len(next(iter(fs.values()))["full_tree"]["cub_by_stage"]))) + " |",
              "|---|" + "---|" * len(next(iter(fs.values()))["full_tree"]["cub_by_stage"])]
    for name, s in fs.items():
        t = s["full_tree"]
        lines.append(f"| {name} | " + " | ".join(
            f"{_pct(c)} / {_pct(v)} / {r:.0f}" for c, v, r in zip(t["cub_by_stage"], t["weighted_coverage_by_stage"],
                                                               t["regions_by_stage"])) + " |")
    lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--split-set", default="default")
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--train-frames", type=int, default=None)
    p.add_argument("--test-frames", type=int, default=None)
    p.add_argument("--feature-sets", default="rgb,depth,rgbd")
    p.add_argument("--root", default=None, help="dataset store root (default $NYUD_HOME)")
    p.add_argument("--no-ucm", action="store_true", help="skip the UCM, biased and ground-truth trees")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--submissions", type=Path, default=None,
                   help="also write every trained method's submission here (score with `nyud score`)")
    args = p.parse_args(argv)
    from nyud.baselines.interface import parse_config

    config = parse_config(SegmentationConfig, args.overrides)
    with one_thread():
        report = run(args.dataset, args.output, config=config, split_set=args.split_set,
                     train_frames=args.train_frames, test_frames=args.test_frames,
                     feature_sets=tuple(s for s in args.feature_sets.split(",") if s), root=args.root,
                     oracles=not args.no_ucm, submissions=args.submissions)
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Task ``instance``: a region id per pixel, scored by coverage (thesis 5.6, Table 5.4).

Payload: one 16-bit PNG per frame (region ids ``1..65535``, any numbering, 0 = no region).
Optionally (manifest ``classes`` declared, :mod:`nyud.metrics.classsets`) a semantic class per
region in ``classes.json`` ``{frame_id: {"<region id>": class 1..K}}``: the labels it implies
(every pixel of a region takes its class; regions without a class are unpredicted) are also
scored with the semantic metrics, the by-product of Table 5.4 / Figure 5.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.metrics.tasks.semantic import (
    SEMANTIC_KEYS,
    class_set_fields,
    declared_class_set,
    png_bytes,
    score_labels,
)
from nyud.metrics.tasks.spec import Column, FrameFile, Payload, Task, TaskOutput

CLASSES_JSON = "classes.json"
INSTANCE_PNG = FrameFile("png", (".png",), "16-bit region ids, 0 = no region")


@dataclass(frozen=True)
class InstanceContext:
    class_set: object = None


class InstanceAccumulator:
    """Coverage, and (with classes) the semantic confusion of the implied labels; exact merge."""

    def __init__(self, convention: str, semantic=None) -> None:
        from nyud.metrics.coverage import CoverageAccumulator, PurityAccumulator

        self.coverage = CoverageAccumulator(convention)
        self.purity = PurityAccumulator()
        self.semantic = semantic

    def merge(self, other: InstanceAccumulator) -> InstanceAccumulator:
        self.coverage.merge(other.coverage)
        self.purity.merge(other.purity)
        if self.semantic is not None:
            self.semantic.merge(other.semantic)
        return self


def implied_labels(regions: np.ndarray, classes: dict[int, int]) -> np.ndarray:
    """Each pixel's class from its region's class (0 where the region has none). One lookup."""
    top = int(regions.max()) if regions.size else 0
    lut = np.zeros(top + 1, dtype=np.uint16)
    for region, cls in classes.items():
        if region <= top:
            lut[region] = cls
    return lut[regions]


class InstanceTask(Task):
    name = "instance"
    summary = "a region id per pixel (coverage), optionally a class per region (Table 5.4)"
    order = 20
    headline = "weighted_coverage"
    result_keys = ("weighted_coverage", "unweighted_coverage", "purity", "mean_region_purity") + SEMANTIC_KEYS + (
        "per_class_accuracy", "per_class_iou", "confusion", "unpredicted_pixels")
    count_keys = ("images", "regions")
    fraction_keys = frozenset({"weighted_coverage", "unweighted_coverage", "purity", "mean_region_purity",
                               *SEMANTIC_KEYS})
    list_keys = frozenset({"per_class_accuracy", "per_class_iou", "unpredicted_pixels"})
    plots = ("coverage-features", "instance-summary")
    columns = (Column("weighted_coverage", "Weighted coverage"),
               Column("unweighted_coverage", "Unweighted coverage"),
               Column("class_accuracy", "Class acc. (implied labels)"))
    comparable_fields = ("class_set",)
    manifest_keys = {"classes": "optional: the class set of classes.json (then required)"}

    def context(self, manifest, ground_truth, names, options, problems):
        return InstanceContext(declared_class_set(manifest, names, options, problems, required=False))

    def layout(self, ctx):
        return Payload(frame_files=(INSTANCE_PNG,),
                       json_files=(CLASSES_JSON,) if ctx.class_set is not None else ())

    def accumulator(self, ctx, options):
        semantic = None
        if ctx.class_set is not None:
            from nyud.metrics.semantic import SemanticAccumulator

            semantic = SemanticAccumulator(ctx.class_set.num_classes,
                                           unpredicted=options.unpredicted_mode,
                                           class_mean=options.class_mean)
        return InstanceAccumulator(options.coverage_convention, semantic)

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.coverage import (
            coverage_from_histogram,
            gt_region_ids,
            purity_from_histogram,
        )
        from nyud.metrics.overlap import JointHistogram, joint_histogram
        from nyud.metrics.tasks.readers import present_ids, region_class_map

        ann = frame.annotation
        prediction = frame.label_png("png")
        classes = None
        if ctx.class_set is not None:
            entry = frame.json_entry(CLASSES_JSON)
            classes = region_class_map(entry, f"{CLASSES_JSON}: frame {frame.frame_id}",
                                       present_ids(prediction), ctx.class_set.num_classes,
                                       f"class ({ctx.class_set.name})")
        if options.region_min_pixels:
            from nyud.regions import region_map

            target, _ = region_map(ann.labels, ann.instances, options.region_min_pixels)
        else:
            target = gt_region_ids(ann.labels, ann.instances)
        hist = joint_histogram(target, prediction)
        result = coverage_from_histogram(hist, acc.coverage.settings)
        acc.coverage.add(result)
        out = result.to_dict()
        # purity of the proposed regions (Table 6.3), from the same histogram turned around
        pure = purity_from_histogram(JointHistogram(hist.counts.T, hist.b_ids, hist.a_ids))
        acc.purity.add(pure)
        out["purity"] = pure.weighted_mean if pure.ids.size else None
        if classes is not None:
            out.update(score_labels(ctx.class_set, options, acc.semantic,
                                    implied_labels(prediction, classes), ann.labels,
                                    where=frame.members["png"]))
        return out

    def finish(self, ctx, options, acc):
        metrics = acc.coverage.compute()
        counts = {"images": metrics.pop("images")}
        purity = acc.purity.compute()  # pooled over proposed regions, and their mean
        counts["regions"] = purity.pop("regions")
        metrics.update(purity)
        fields = {}
        if acc.semantic is not None:
            metrics.update(acc.semantic.compute().to_dict())
            fields = class_set_fields(ctx.class_set)
        return TaskOutput(metrics, counts, fields)

    def encode(self, predictions, *, manifest):
        files = {f"{fid}.png": png_bytes(p.labels) for fid, p in predictions.items()}
        if any(p.region_classes is not None for p in predictions.values()):
            import json

            manifest.setdefault("classes", "vocabulary")
            body = {fid: {str(r): int(c) for r, c in (p.region_classes or {}).items()}
                    for fid, p in predictions.items()}
            files[CLASSES_JSON] = (json.dumps(body, sort_keys=True, separators=(",", ":"))
                                   + "\n").encode()
        return files


TASK = InstanceTask()

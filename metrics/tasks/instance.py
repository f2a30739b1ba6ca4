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
        self.purity = PurityAccumulator()  # Table 6.3's purity of the predicted regions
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
    count_keys = ("images",)
    fraction_keys = frozenset({"weighted_coverage", "unweighted_coverage", "purity", "mean_region_purity",
                               *SEMANTIC_KEYS})
    list_keys = frozenset({"per_class_accuracy", "per_class_iou", "unpredicted_pixels"})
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
        from nyud.metrics.coverage import coverage_from_histogram, gt_region_ids
        from nyud.metrics.overlap import joint_histogram
        from nyud.metrics.tasks.readers import present_ids, region_class_map

        ann = frame.annotation
        prediction = frame.label_png("png")
        classes = None
        if ctx.class_set is not None:
            entry = frame.json_entry(CLASSES_JSON)
            classes = region_class_map(entry, f"{CLASSES_JSON}: frame {frame.frame_id}",
                                       present_ids(prediction), ctx.class_set.num_classes,
                                       f"class ({ctx.class_set.name})")
        if options.min_region_pixels:
            from nyud.regions import region_map

            target, _ = region_map(ann.labels, ann.instances, options.min_region_pixels)
        else:
            target = gt_region_ids(ann.labels, ann.instances)
        result = coverage_from_histogram(joint_histogram(target, prediction), acc.coverage.settings)
        acc.coverage.add(result)
        out = result.to_dict()
        out["purity"] = acc.purity.update(prediction, target).weighted_mean
        if classes is not None:
            out.update(score_labels(ctx.class_set, options, acc.semantic,
                                    implied_labels(prediction, classes), ann.labels,
                                    where=frame.members["png"]))
        return out

    def finish(self, ctx, options, acc):
        metrics = acc.coverage.compute()
        counts = {"images": metrics.pop("images")}
        # purity (Table 6.3): pooled over every predicted region of every image,
        # Σ_s max_g |r_g ∩ r_s| / Σ_s |r_s|; mean_region_purity: the mean over the regions
        pur = acc.purity.compute()
        metrics.update({k: pur[k] for k in ("purity", "mean_region_purity") if k in pur})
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

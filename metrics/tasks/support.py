"""Task ``support``: one supporter and type per region (thesis 7.3.1, Table 7.3).

Payload: ``support.json`` ``{frame_id: [[supported, supporter, type], ...]}`` in the region ids
of the manifest's region source (:mod:`._regions`); with ``"regions": "segmentation"`` also one
segmentation PNG per frame, and the ground truth is transferred onto the segments
(:func:`nyud.metrics.support.transfer_support`).
"""

from __future__ import annotations

from nyud.metrics.tasks._regions import RegionTask, frame_regions, json_bytes
from nyud.metrics.tasks.spec import Column, TaskOutput

SUPPORT_JSON = "support.json"
COUNT_KEYS = ("support_labelled", "support_predicted", "support_correct_agnostic",
              "support_correct_aware")


def floor_test(options):
    from nyud.metrics.structure import structure_class_of

    mapping = options.structure_mapping
    return lambda name: structure_class_of(name, mapping) == 1


def ground_truth_rows(annotation, options, segments=None):
    """The ground-truth support rows a prediction is scored against, and their region image.

    On ground-truth regions: :func:`nyud.metrics.support.relations_from_annotation` (regions of
    at least ``options.region_min_pixels`` pixels). On segmented regions (``segments`` given) the
    rows are transferred onto the segments (section 7.3.1,
    :func:`nyud.metrics.support.transfer_support`) and the region image is ``segments``. The
    scorer and the page's support drawings both use this, so a drawing judges exactly as the
    score does.
    """
    from nyud.metrics.support import relations_from_annotation, transfer_support

    is_floor = floor_test(options)
    rows, regions = relations_from_annotation(annotation, is_floor=is_floor,
                                              min_pixels=options.region_min_pixels)
    if segments is None:
        return rows, regions
    floor_labels = [k for k, name in enumerate(annotation.names, start=1) if is_floor(name)]
    rows = transfer_support(rows, regions, segments, annotation.labels,
                            floor_labels=floor_labels, order=options.transfer_order)
    return rows, segments


class SupportTask(RegionTask):
    name = "support"
    summary = "a supporter and support type per region (Table 7.3)"
    order = 50
    headline = "support_type_aware"  # the stricter of Table 7.3's two accuracies
    result_keys = ("support_type_aware", "support_type_agnostic")
    count_keys = COUNT_KEYS
    fraction_keys = frozenset(result_keys)
    plots = ("support-",)
    columns = (Column("support_type_aware", "Type aware"),
               Column("support_type_agnostic", "Type agnostic"))
    json_file = SUPPORT_JSON

    def accumulator(self, ctx, options):
        from nyud.metrics.support import SupportAccumulator

        return SupportAccumulator(missing=options.support_missing_mode)

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.support import support_counts
        from nyud.metrics.tasks.readers import support_rows

        entry = frame.json_entry(SUPPORT_JSON)
        regions, valid = frame_regions(ctx, options, frame)
        rows = support_rows(entry, f"{SUPPORT_JSON}: frame {frame.frame_id}", valid,
                            duplicates=options.support_duplicates)
        gt_rows, _ = ground_truth_rows(frame.annotation, options,
                                       segments=regions if ctx.segmented else None)
        counts = support_counts(rows, gt_rows, duplicates=options.support_duplicates)
        acc.add(counts)
        d = counts.to_dict(options.support_missing_mode)
        return {"support_type_agnostic": d["support_type_agnostic"],
                "support_type_aware": d["support_type_aware"]}

    def finish(self, ctx, options, acc):
        metrics = acc.compute()
        counts = {key: metrics.pop(key) for key in COUNT_KEYS}
        return TaskOutput(metrics, counts, {"regions": ctx.regions})

    def encode(self, predictions, *, manifest):
        return {SUPPORT_JSON: json_bytes({fid: p.support for fid, p in predictions.items()})}


TASK = SupportTask()

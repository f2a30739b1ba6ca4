"""Task ``structure``: a structure class per region (thesis 7.3.2, Table 7.4).

Payload: ``structure.json`` ``{frame_id: {"<region id>": class 1..4}}`` (1 ground, 2 structure,
3 furniture, 4 prop) in the region ids of the manifest's region source (:mod:`._regions`). A
region's truth is the majority structure class of its pixels' labels.
"""

from __future__ import annotations

from nyud.metrics.tasks._regions import RegionTask, frame_regions, json_bytes
from nyud.metrics.tasks.spec import Column, TaskOutput

STRUCTURE_JSON = "structure.json"


class StructureTask(RegionTask):
    name = "structure"
    summary = "a structure class (ground, structure, furniture, prop) per region (Table 7.4)"
    order = 60
    headline = "structure_accuracy"
    result_keys = ("structure_accuracy", "structure_mean_class_accuracy",
                   "structure_per_class_accuracy", "structure_confusion", "structure_unpredicted")
    fraction_keys = frozenset({"structure_accuracy", "structure_mean_class_accuracy"})
    list_keys = frozenset({"structure_per_class_accuracy", "structure_unpredicted"})
    plots = ("structure-summary", "structure-confusion")
    columns = (Column("structure_accuracy", "Overall"),
               Column("structure_mean_class_accuracy", "Mean class"))
    json_file = STRUCTURE_JSON

    def accumulator(self, ctx, options):
        from nyud.metrics.structure import StructureAccumulator

        return StructureAccumulator(unpredicted=options.unpredicted_mode,
                                    class_mean=options.class_mean)

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.semantic import scores_from_confusion
        from nyud.metrics.structure import (
            label_structure_table,
            region_structure_classes,
            structure_confusion,
            structure_dict,
        )
        from nyud.metrics.tasks.readers import region_class_map

        entry = frame.json_entry(STRUCTURE_JSON)
        regions, valid = frame_regions(ctx, options, frame)
        pred = region_class_map(entry, f"{STRUCTURE_JSON}: frame {frame.frame_id}", valid, 4,
                                "structure class")
        ann = frame.annotation
        lut = label_structure_table(ann.names, options.structure_mapping)
        truth = region_structure_classes(regions, ann.labels, lut)
        conf = structure_confusion(pred, truth)
        acc.add_confusion(conf)
        return structure_dict(scores_from_confusion(conf, options.unpredicted_mode,
                                                    class_mean=options.class_mean),
                              with_confusion=False)

    def finish(self, ctx, options, acc):
        return TaskOutput(acc.compute(), {}, {"regions": ctx.regions})

    def encode(self, predictions, *, manifest):
        return {STRUCTURE_JSON: json_bytes({fid: {str(r): int(c) for r, c in p.structure.items()}
                                            for fid, p in predictions.items()})}


TASK = StructureTask()

"""Task ``region-classes``: a semantic class per ground-truth region (thesis 5.9.3, Table 5.3).

Recorded by its driver (``baselines/segmentation/region_features_table.py``, through
:func:`nyud.leaderboard.records.reported_result`), never scored from a submission: the regions,
their features and the train/val/test split of regions are the driver's own, so ``nyud score``
refuses a submission naming this task. Its results are therefore always "reported".

Metrics (over the test regions, fractions): ``region_accuracy``, correctly classified regions /
regions, and ``region_class_accuracy``, the mean diagonal of the row-normalised region confusion
matrix (Table 5.3's "Conf Matrix Mean Diagonal"). Count: ``regions``. Results are ranked within
one declared class set (``class_set``, ``inst20`` for Table 5.3).
"""

from __future__ import annotations

from nyud.metrics.tasks.spec import Column, Task

REGION_KEYS = ("region_accuracy", "region_class_accuracy")


class RegionClassesTask(Task):
    name = "region-classes"
    summary = "a class per ground-truth region, recorded by the Table 5.3 driver (not scored from a submission)"
    order = 15
    headline = "region_accuracy"
    result_keys = REGION_KEYS
    count_keys = ("regions",)
    fraction_keys = frozenset(REGION_KEYS)
    columns = (Column("region_accuracy", "Accuracy"), Column("region_class_accuracy", "Mean diagonal"))
    comparable_fields = ("class_set",)
    scored = False
    plots = ("region-classes-summary",)

    def layout(self, ctx):
        raise NotImplementedError("task region-classes is recorded by its driver, not scored")


TASK = RegionClassesTask()

"""nyud.metrics: the metrics the benchmark is judged by, and submission scoring.

One module per responsibility (docs/metrics.md has every formula and convention):

============== =====================================================================
module         what
============== =====================================================================
overlap        joint histogram of two label images (the one primitive: one bincount)
semantic       confusion matrix, class accuracy, pixel accuracy, IoU
coverage       weighted/unweighted coverage, purity, coverage loss, surrogate loss
cub            coverage upper bound of a segmentation tree (exact integer program)
support        support accuracy (type-agnostic/-aware), GT transfer to segments
structure      structure-class overall and mean class accuracy
extent         boundary-band (trimap) error of binary extents
completion     scene-completion occupancy accuracy at a matched false-positive rate
submission     reading submissions safely (folder/zip, manifest, PNG, JSON)
scoring        scoring a submission against a dataset version -> result record
report         rendering a result as a table
============== =====================================================================

Every metric has a plain function ``f(prediction, target)`` and an accumulator with
``update(prediction, target)``, ``compute()`` and ``merge(other)``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "joint_histogram": "overlap",
    "semantic_scores": "semantic", "confusion_matrix": "semantic",
    "SemanticAccumulator": "semantic",
    "coverage_scores": "coverage", "purity": "coverage", "coverage_loss": "coverage",
    "surrogate_loss": "coverage", "gt_region_ids": "coverage", "CoverageAccumulator": "coverage",
    "PurityAccumulator": "coverage",
    "SegmentationTree": "cub", "coverage_upper_bound": "cub", "CUBAccumulator": "cub",
    "support_accuracy": "support", "support_counts": "support", "transfer_support": "support",
    "SupportAccumulator": "support",
    "structure_scores": "structure", "StructureAccumulator": "structure",
    "boundary_band_error": "extent", "BoundaryBandAccumulator": "extent",
    "accuracy_at_fpr": "completion", "matched_fpr_comparison": "completion",
    "CompletionAccumulator": "completion",
    "score_submission": "scoring", "ScoreOptions": "options",
    "get_task": "tasks", "task_names": "tasks", "resolve_class_set": "classsets",
    "render_table": "report",
}

__all__ = sorted(_EXPORTS)



def __getattr__(name: str):
    # lazy: `import nyud.metrics` stays cheap (scipy/OR-Tools load only when used)
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'nyud.metrics' has no attribute {name!r}")
    return getattr(importlib.import_module(f"nyud.metrics.{module}"), name)

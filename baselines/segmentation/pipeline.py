"""Chapter 5's per-frame pipeline: now in the shared room :mod:`nyud.baselines.hierarchy.pipeline`
(chapters 6-7 use it too); these names are re-exported for chapter 5's modules."""

from nyud.baselines.hierarchy.pipeline import (  # noqa: F401
    FrameArrays,
    annotated_boundary_maps,
    fit_boundary_classifier,
    fit_boundary_classifier_streamed,
    frame_arrays,
    frame_inputs,
    greedy_training_frames,
    gt_boundary,
    map_frames,
    split_arrays,
    truth_regions,
)

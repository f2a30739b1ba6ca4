"""Biased segmentation trees (thesis sections 5.1.2 and 5.4.2) and height-1 ground-truth trees.

A biased tree contains a given planar segmentation (the *biasing* one; the ground truth during
training) as one of its cuts. nyud builds it as section 5.4.2 describes, with one deliberate
reading:

1. threshold the UCM at ``base_threshold`` to get base regions;
2. split them by every biasing region (their intersections are the leaves);
3. merge leaves by mean boundary probability (:func:`~.merge.greedy_merge`, ``mean`` linkage)
   but **never across a biasing edge** before the biasing level. The thesis gives such edges
   "weight 0", which only keeps the biasing segmentation as a cut under the edge-removal reading
   of section 5.4.1; in a boundary-strength tree weight 0 would merge them *first*, so nyud
   blocks them instead (thesis-notes.md, section 5.4.2);
4. the merge forest thresholded at ``thresholds`` gives the levels below the biasing
   segmentation, which is the next level;
5. a coarser part "repeating this process starting from the ground truth regions": the biasing
   regions are merged by mean boundary probability and thresholded at ``coarse_thresholds``;
   the whole-image root closes the tree.

Unlabelled ground truth (0) counts as one biasing region like any other, so the ground truth's
regions are exactly one cut and the tree's CUB on them is 1.
"""

from __future__ import annotations

import numpy as np

from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential
from nyud.baselines.hierarchy.merge import greedy_merge, horizontal_cut
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.baselines.hierarchy.ucm import DEFAULT_THRESHOLDS, UCMHierarchy, mean_boundary_hierarchy
from nyud.errors import ValidationError
from nyud.metrics.cub import SegmentationTree


def _mean_boundary_levels(labels: np.ndarray, prob: np.ndarray, thresholds, *, blocked_by=None):
    """Cuts of the mean-boundary merge forest of ``labels`` at each threshold (pixel label maps)."""
    labels, n = relabel_sequential(labels)
    adj = region_adjacency(labels, n)
    blocked = None
    if blocked_by is not None:
        blocked = blocked_by[adj.edges[:, 0]] != blocked_by[adj.edges[:, 1]]
    history = greedy_merge(n, adj.edges, adj.boundary_mean(prob), lengths=adj.boundary_length(),
                           linkage="mean", blocked=blocked)
    return labels, [horizontal_cut(history, t)[labels] for t in thresholds]


def biased_tree(prob: np.ndarray, bias: np.ndarray, *, base_threshold: float = 0.1,
                thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
                coarse_thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
                hierarchy: UCMHierarchy | None = None,
                base: np.ndarray | None = None) -> tuple[SegmentationTree, np.ndarray]:
    """The biased tree of ``prob`` towards the segmentation ``bias`` (module docstring).

    Parameters
    ----------
    prob
        ``(H, W)`` boundary probability.
    bias
        ``(H, W)`` int biasing segmentation (e.g. the ground-truth region map, 0 = unlabelled,
        kept as its own region).
    base
        Base regions instead of the UCM cut at ``base_threshold`` (``hierarchy`` reuses a UCM).

    Returns ``(tree, altitudes)`` with altitude = level index (0 leaves, ..., the biasing level at
    ``len(thresholds) + 1``, then the coarse levels and the root).
    """
    bias = np.asarray(bias)
    if bias.shape != np.shape(prob):
        raise ValidationError("biasing segmentation and boundary map differ in size", field="bias",
                              expected=np.shape(prob), got=bias.shape)
    if base is None:
        hierarchy = hierarchy or mean_boundary_hierarchy(prob)
        base = hierarchy.cut(base_threshold)
    bias_ids, bias_labels = np.unique(bias.ravel(), return_inverse=True)
    bias_labels = bias_labels.reshape(bias.shape)
    leaves, _ = relabel_sequential(np.asarray(base, np.int64) * bias_ids.size + bias_labels)
    n_leaves = int(leaves.max()) + 1
    bias_of_leaf = np.zeros(n_leaves, np.int64)
    bias_of_leaf[leaves.ravel()] = bias_labels.ravel()
    leaves, fine = _mean_boundary_levels(leaves, prob, sorted(thresholds), blocked_by=bias_of_leaf)
    _, coarse = _mean_boundary_levels(bias_labels, prob, sorted(coarse_thresholds))
    levels = [leaves, *fine, bias_labels, *coarse]
    return tree_from_levels(levels, list(range(len(levels))))


def ground_truth_tree(regions: np.ndarray) -> tuple[SegmentationTree, np.ndarray]:
    """Height-1 tree of a segmentation: its regions (0 = unlabelled is one region) under one root."""
    return tree_from_levels([np.asarray(regions)])

"""Segmentation trees shared by the chapters (thesis chapter 5): region adjacency, the initial
oversegmentation, the generic greedy merge loop, UCM trees, biased and ground-truth trees.

Every builder returns ``(tree, altitudes)`` with ``tree`` a
:class:`nyud.metrics.cub.SegmentationTree`; :func:`.trees.stages` turns altitudes into merge
stages. Chapters call these instead of importing chapter 5 (``baselines/segmentation``).
"""

from nyud.baselines.hierarchy.adjacency import Adjacency, region_adjacency, relabel_sequential
from nyud.baselines.hierarchy.biased import biased_tree, ground_truth_tree
from nyud.baselines.hierarchy.merge import LINKAGES, MergeHistory, greedy_merge, horizontal_cut
from nyud.baselines.hierarchy.oversegment import OversegmentConfig, oversegment
from nyud.baselines.hierarchy.trees import check_tree, stages, tree_from_levels
from nyud.baselines.hierarchy.ucm import UCMHierarchy, mean_boundary_hierarchy, ucm_tree

__all__ = [
    "LINKAGES", "Adjacency", "MergeHistory", "OversegmentConfig", "UCMHierarchy", "biased_tree", "check_tree",
    "greedy_merge", "ground_truth_tree", "horizontal_cut", "mean_boundary_hierarchy", "oversegment",
    "region_adjacency", "relabel_sequential", "stages", "tree_from_levels", "ucm_tree",
]

"""Standard segmentation trees from an ultrametric contour map (thesis section 5.4.1).

The boundary probability map becomes a 4-adjacency pixel graph (edge weight = the larger of
its two pixels' probabilities); higra's ``mean_pb_hierarchy`` (Arbelaez et al. PAMI'11, the
UCM without gPb's gradient estimation) builds the watershed superpixels and merges them by
mean boundary probability. Its saliency is the UCM: ``UCM(p, q) = altitude[lca(p, q)]``.

The tree is then the thesis's: threshold the UCM at several levels (edges below the threshold
are removed, regions are the connected components) and stack the nested partitions
(:func:`nyud.baselines.hierarchy.trees.tree_from_levels`); node altitudes are the thresholds.

Levels (:func:`thresholds_for_regions`): the thesis does not give its thresholds. nyud chooses
them on the *training* split, never on test: level ``k``'s threshold is the quantile of the
training frames' UCM values (the altitudes of their merges, pooled) at which the training
frames have ``regions[k]`` regions on average. A fixed grid (0.1, ..., 0.9) suits a boundary
map only if its values spread over [0, 1], which a calibrated probability (mostly below 0.3
here) does not.

Smoothing (:func:`smoothed_boundary`): the per-pixel learned map is noisy, and its watershed
has thousands of tiny basins along every contour that mean-boundary merging keeps to the end
(they border strong boundaries on all sides), so coarse levels spend their regions on them
while large, weakly separated regions merge early. gPb, which the UCM was designed on, is smooth
at this scale; a Gaussian of ``sigma`` pixels before the watershed gives the same here. The
chapter-5 methods choose ``sigma`` on the training split (``SegmentationConfig.ucm_smooth_sigma``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.errors import ValidationError
from nyud.metrics.cub import SegmentationTree

#: default UCM thresholds (finest first) of the standard tree's levels
DEFAULT_THRESHOLDS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


@dataclass(frozen=True)
class UCMHierarchy:
    """higra's mean-boundary hierarchy of a boundary map, on its watershed superpixels.

    ``superpixels``: ``(H, W)`` leaf of each pixel; ``tree``/``altitudes``: the higra tree
    (leaves = superpixels).
    """

    superpixels: np.ndarray
    tree: object
    altitudes: np.ndarray

    def cut(self, threshold: float) -> np.ndarray:
        """``(H, W)`` regions of the UCM thresholded at ``threshold`` (merges at altitude <= it)."""
        return self.superpixel_cuts([threshold])[0][self.superpixels]

    def superpixel_cuts(self, thresholds) -> list[np.ndarray]:
        """Region of each superpixel at each threshold (one horizontal-cut explorer for all)."""
        import higra as hg

        explorer = hg.HorizontalCutExplorer(self.tree, self.altitudes)
        return [np.asarray(explorer.horizontal_cut_from_altitude(t).labelisation_leaves(self.tree, handle_rag=False))
                for t in thresholds]

    def ucm(self) -> np.ndarray:
        """The UCM on pixel edges: ``(H, W - 1)`` horizontal and ``(H - 1, W)`` vertical neighbours."""
        import higra as hg

        sal = hg.saliency(self.tree, self.altitudes)  # on the superpixel adjacency graph
        rag = hg.CptHierarchy.get_leaf_graph(self.tree)
        lookup = {}
        for (u, v), s in zip(zip(*rag.edge_list()), sal):
            lookup[(int(u), int(v))] = lookup[(int(v), int(u))] = float(s)
        sp = self.superpixels

        def edge_values(a, b):
            out = np.zeros(a.shape)
            differ = a != b
            out[differ] = [lookup[(int(x), int(y))] for x, y in zip(a[differ], b[differ])]
            return out

        return edge_values(sp[:, :-1], sp[:, 1:]), edge_values(sp[:-1, :], sp[1:, :])


def smoothed_boundary(prob: np.ndarray, sigma: float) -> np.ndarray:
    """The boundary map blurred by a Gaussian of ``sigma`` pixels (0: unchanged), float32."""
    prob = np.asarray(prob, np.float32)
    if sigma <= 0:
        return prob
    import cv2

    return cv2.GaussianBlur(prob, (0, 0), float(sigma))


def monotone_altitudes(parents: np.ndarray, altitudes: np.ndarray) -> np.ndarray:
    """Max-correct altitudes so they never decrease rootwards (mean-boundary merging can propose a
    weaker boundary after a stronger one). ``parents``: higra order, every parent after its children."""
    alt = altitudes.copy()
    for node in range(len(parents)):
        p = parents[node]
        if p != node and alt[p] < alt[node]:
            alt[p] = alt[node]
    return alt


def mean_boundary_hierarchy(prob: np.ndarray) -> UCMHierarchy:
    """higra's ``mean_pb_hierarchy`` of a boundary probability map (module docstring)."""
    import higra as hg

    prob = np.asarray(prob, np.float64)
    graph = hg.get_4_adjacency_graph(prob.shape)
    weights = hg.weight_graph(graph, prob, hg.WeightFunction.max)
    tree, altitudes = hg.mean_pb_hierarchy(graph, weights)
    altitudes = monotone_altitudes(np.asarray(tree.parents()), np.asarray(altitudes, np.float64))
    rag = hg.CptHierarchy.get_leaf_graph(tree)
    superpixels = np.asarray(hg.CptRegionAdjacencyGraph.get_vertex_map(rag)).reshape(prob.shape)
    return UCMHierarchy(superpixels.astype(np.int64), tree, np.asarray(altitudes, np.float64))


def thresholds_for_regions(hierarchies, regions) -> tuple[float, ...]:
    """UCM thresholds at which the hierarchies have ``regions[k]`` regions on average (finest first).

    ``hierarchies``: :class:`UCMHierarchy` of the training frames (or ``(n_leaves, merge
    altitudes)`` pairs). A cut at threshold ``t`` keeps the merges of altitude ``<= t``
    (altitudes never decrease rootwards), so frame ``f`` has ``n_f - #{merges <= t}`` regions;
    the mean over frames is ``R`` when ``t`` is the ``(sum_f n_f - F R)``-th smallest of the
    pooled merge altitudes. Returns strictly increasing thresholds (duplicates dropped).
    """
    counts, pooled = [], []
    for h in hierarchies:
        if isinstance(h, UCMHierarchy):
            n_leaves = int(h.tree.num_leaves())
            merges = np.asarray(h.altitudes)[n_leaves:]
        else:
            n_leaves, merges = int(h[0]), np.asarray(h[1], np.float64)
        counts.append(n_leaves)
        pooled.append(merges)
    if not counts:
        raise ValidationError("no training hierarchies to choose UCM levels on", field="hierarchies",
                              expected=">= 1 frame", got=0)
    pooled = np.sort(np.concatenate(pooled))
    total, frames = int(np.sum(counts)), len(counts)
    out = []
    for r in sorted((float(v) for v in regions), reverse=True):  # many regions = a low threshold
        k = int(round(total - frames * r))
        k = min(max(k, 1), len(pooled))
        t = float(pooled[k - 1]) if len(pooled) else 0.0
        if not out or t > out[-1]:
            out.append(t)
    return tuple(out)


def ucm_tree(prob: np.ndarray, *, thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
             hierarchy: UCMHierarchy | None = None) -> tuple[SegmentationTree, np.ndarray]:
    """Standard tree of a boundary map: the UCM thresholded at ``thresholds`` (module docstring).

    Returns ``(tree, altitudes)``: leaves (the finest threshold's regions) at 0, every other node
    at the threshold of the level where it first appears, the whole-image root above.
    """
    hierarchy = hierarchy or mean_boundary_hierarchy(prob)
    # levels over the superpixels (a few thousand), then the leaves mapped to the pixels once
    levels = hierarchy.superpixel_cuts(sorted(thresholds))
    tree, altitudes = tree_from_levels(levels, list(sorted(thresholds)))
    return SegmentationTree(tree.leaf_map[hierarchy.superpixels], tree.parent), altitudes


def ucm_level_altitudes(thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS) -> np.ndarray:
    """Altitude of each level of :func:`ucm_tree` (leaves 0, ..., root), for
    :func:`~nyud.baselines.hierarchy.trees.stages`."""
    t = sorted(thresholds)
    return np.array([0.0, *t[1:], t[-1] + 1.0])

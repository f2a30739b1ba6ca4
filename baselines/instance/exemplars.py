"""Exemplars of a segmentation tree and the training targets of chapter 6 (§6.1.1, §6.1.2).

An *exemplar* is a node of a :class:`~nyud.metrics.cub.SegmentationTree` (its pixels are those of
the leaves below it). For every exemplar ``r`` and ground-truth region ``g``:

- overlap ``O(g, r) = |g ∩ r| / |g ∪ r|`` and purity ``Π(g, r) = |g ∩ r| / |r|`` (§6.1.2,
  eq. 6.8; region sizes count every pixel, as :func:`nyud.metrics.cub.node_overlaps` does).

**Subselection targets (§6.1.1).** The thesis trains the subselection model on targets that
"combine coverage and purity" without giving the rule. Ours (stated here and in the docs): the
quality of exemplar ``r`` for ground-truth region ``g`` is ``s(g, r) = O(g, r) + Π(g, r) - 1``;
each region ``g`` nominates its best exemplar ``r_g = argmax_r s(g, r)`` (lowest index on ties)
when ``s(g, r_g) > 0`` (both covering and pure: ``O + Π > 1``), and the target is the
incomplete tree cut (at most one exemplar per leaf-to-root path, eq. 6.4) of nominated exemplars
maximising ``Σ s`` (:func:`subselection_targets`, the A.3 DP of
:func:`nyud.baselines.inference.tree_cut.tree_cut_dp`). So every object has at most one target
exemplar, as the thesis's Figure 6.1 argues (one pure region per object, which stage 2 grows);
an exemplar is nominated by at most one region (``s > 0`` for two regions would need
``O₁ + O₂ + Π₁ + Π₂ > 2``, while ``O ≤ Π`` and ``Π₁ + Π₂ ≤ 1``). Earlier sessions counted every
exemplar with ``s_r > 0`` for its best region, which made each pure fragment of a poorly
segmented object a target (269 targets for the 11 regions of the bench frame) and a trained
model select hundreds of exemplars.

**Pixel-assignment training set (eq. 6.8).** For each ground-truth region, the exemplar of the
structureless pool maximising ``O + τ Π`` (:func:`pixel_assignment_selection`); pixels of ``g``
then have that exemplar as their target label. The thesis leaves ``τ`` open (to be chosen on
validation data); it is a parameter here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.tree_cut import tree_cut_dp
from nyud.metrics.cub import SegmentationTree, node_overlaps


@dataclass(frozen=True)
class ExemplarOverlaps:
    """Overlap statistics of every exemplar (tree node) with every ground-truth region.

    Attributes
    ----------
    gt_ids
        ``(G,)`` ground-truth region ids (void excluded).
    gt_sizes, node_sizes
        ``(G,)`` and ``(R,)`` pixel counts.
    inter, overlap, purity
        ``(G, R)`` ``|g ∩ r|``, ``O(g, r)`` and ``Π(g, r)``.
    """

    gt_ids: np.ndarray
    gt_sizes: np.ndarray
    node_sizes: np.ndarray
    inter: np.ndarray
    overlap: np.ndarray
    purity: np.ndarray

    @property
    def best_gt(self) -> np.ndarray:
        """``(R,)`` index into ``gt_ids`` of each exemplar's best-overlapping region (-1: none)."""
        if self.overlap.shape[0] == 0:
            return np.full(self.overlap.shape[1], -1)
        best = np.argmax(self.overlap, axis=0)
        return np.where(self.overlap.max(axis=0) > 0, best, -1)


def exemplar_overlaps(tree: SegmentationTree, truth: np.ndarray, *, void: int = 0) -> ExemplarOverlaps:
    """:class:`ExemplarOverlaps` of ``tree``'s nodes with the region map ``truth`` (``void`` = unlabelled)."""
    gt_ids, gt_sizes, node_sizes, inter, iou = node_overlaps(tree, truth, target_void=void)
    purity = inter / np.maximum(node_sizes[None, :], 1)
    return ExemplarOverlaps(gt_ids, gt_sizes, node_sizes, inter, iou, purity)


def exemplar_quality(ov: ExemplarOverlaps) -> np.ndarray:
    """``(R,)`` ``s_r = O(g_r, r) + Π(g_r, r) - 1`` (module docstring); ``-1`` where nothing overlaps."""
    best = ov.best_gt
    r = np.arange(ov.overlap.shape[1])
    g = np.maximum(best, 0)
    if ov.overlap.shape[0] == 0:
        return np.full(r.size, -1.0)
    q = ov.overlap[g, r] + ov.purity[g, r] - 1.0
    return np.where(best >= 0, q, -1.0)


def subselection_targets(parent: np.ndarray, ov: ExemplarOverlaps) -> np.ndarray:
    """``(R,)`` bool target exemplars (module docstring): per ground-truth region its best
    exemplar by ``s = O + Π - 1`` when ``s > 0``, then the incomplete cut of those maximising ``Σ s``."""
    r = ov.overlap.shape[1]
    score = np.full(r, -1e300)
    if ov.overlap.shape[0]:
        s = ov.overlap + ov.purity - 1.0                     # (G, R)
        best = np.argmax(s, axis=1)
        good = s[np.arange(best.size), best] > 0
        score[best[good]] = s[np.flatnonzero(good), best[good]]
    chosen = tree_cut_dp(parent, score, complete=False).labels
    return chosen & (score > -1e300)


def target_classes(ov: ExemplarOverlaps, gt_classes: np.ndarray, selected: np.ndarray) -> np.ndarray:
    """``(R,)`` target class ``E_m`` of each exemplar: its best region's class if selected, else 0.

    ``gt_classes`` ``(G,)``: the semantic class (1..K) of each ground-truth region of ``ov``.
    """
    best = ov.best_gt
    cls = np.where(best >= 0, np.asarray(gt_classes)[np.maximum(best, 0)], 0)
    return np.where(selected, cls, 0).astype(np.int64)


def pixel_assignment_selection(ov: ExemplarOverlaps, *, tau: float) -> np.ndarray:
    """``(G,)`` the pool exemplar ``argmax_s O(g, s) + τ Π(g, s)`` of each ground-truth region (eq. 6.8)."""
    if ov.overlap.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return np.argmax(ov.overlap + tau * ov.purity, axis=1).astype(np.int64)


def pixel_assignment_targets(truth: np.ndarray, ov: ExemplarOverlaps, selection: np.ndarray) -> np.ndarray:
    """``(H, W)`` target exemplar of each pixel (``y_i = s`` for ``i ∈ r_g``, §6.1.2); -1 elsewhere."""
    truth = np.asarray(truth)
    lut = np.full(int(max(truth.max(initial=0), ov.gt_ids.max(initial=0))) + 1, -1, dtype=np.int64)
    lut[ov.gt_ids] = selection
    return lut[truth]

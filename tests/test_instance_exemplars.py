"""Chapter 6 exemplar targets (§6.1.1, eq. 6.8) and exemplar-label pruning (§6.3.1) on hand-made scenes."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.instance.exemplars import (
    exemplar_overlaps,
    exemplar_quality,
    pixel_assignment_selection,
    pixel_assignment_targets,
    subselection_targets,
    target_classes,
)
from nyud.baselines.instance.pruning import (
    ExemplarPruner,
    PruningConfig,
    exemplar_class_targets,
    pruning_report,
)
from nyud.baselines.serialization import pack, unpack
from nyud.metrics.cub import SegmentationTree

# ground truth: region 1 = left half, region 2 = right half (4 pixels each)
TRUTH = np.array([[1, 1, 2, 2], [1, 1, 2, 2]])
# leaves: 0 = column 0 (pure), 1 = column 1 + (0, 2) (impure), 2 = the rest of region 2
LEAVES = np.array([[0, 1, 1, 2], [0, 1, 2, 2]])
PARENT = np.array([3, 3, 4, 4, -1])  # node 3 = leaves 0+1, node 4 = root


def test_overlap_purity_and_quality_by_hand():
    ov = exemplar_overlaps(SegmentationTree(LEAVES, PARENT), TRUTH)
    np.testing.assert_array_equal(ov.gt_ids, [1, 2])
    np.testing.assert_allclose(ov.overlap[0], [2 / 4, 2 / 5, 0, 4 / 5, 4 / 8])
    np.testing.assert_allclose(ov.purity[1], [0, 1 / 3, 1, 1 / 5, 4 / 8])
    np.testing.assert_allclose(exemplar_quality(ov), [0.5, 0.4 + 2 / 3 - 1, 0.75, 0.6, 0.0])


def test_subselection_targets_are_the_best_incomplete_cut():
    ov = exemplar_overlaps(SegmentationTree(LEAVES, PARENT), TRUTH)
    target = subselection_targets(PARENT, ov)
    # {3, 2}: 0.6 + 0.75 beats {0, 1, 2}: 0.5 + 0.067 + 0.75; the root (s = 0) is never a target
    np.testing.assert_array_equal(target, [False, False, True, True, False])
    np.testing.assert_array_equal(target_classes(ov, np.array([3, 5]), target), [0, 0, 5, 3, 0])


def test_subselection_targets_give_each_region_at_most_one_exemplar():
    # region 1 (4 px) is split into two pure leaves with no pure node joining them; region 2 is leaf 2
    truth = np.array([[1, 1, 1, 1, 2, 2]])
    leaves = np.array([[0, 0, 1, 1, 2, 2]])
    parent = np.array([4, 3, 3, 4, -1])  # node 3 = leaves 1 + 2 (impure), node 4 = root
    ov = exemplar_overlaps(SegmentationTree(leaves, parent), truth)
    target = subselection_targets(parent, ov)
    # leaves 0 and 1 both have s = 0.5 for region 1: only one (the first) is its target; leaf 2 (s = 1) is
    # region 2's. Counting every positive fragment would also take leaf 1.
    np.testing.assert_array_equal(target, [True, False, True, False, False])


def test_pixel_assignment_selection_trades_overlap_for_purity():
    ov = exemplar_overlaps(SegmentationTree(LEAVES, PARENT), TRUTH)
    np.testing.assert_array_equal(pixel_assignment_selection(ov, tau=0.0), [3, 2])
    np.testing.assert_array_equal(pixel_assignment_selection(ov, tau=10.0), [0, 2])  # purity wins
    y = pixel_assignment_targets(np.array([[0, 1], [2, 2]]), ov, np.array([3, 2]))
    np.testing.assert_array_equal(y, [[-1, 3], [2, 2]])


def test_exemplar_class_targets_by_hand():
    overlap = np.array([[0.5, 0.1, 0.0], [0.0, 0.0, 0.3]])  # region 0 class 1, region 1 class 2
    t = exemplar_class_targets(overlap, np.array([1, 2]), 3)
    np.testing.assert_array_equal(t, [[1, 0, 0], [-1, 0, 0], [0, 1, 0]])


def _scene(rng, n_per_class, classes=3, dim=6, noise=0.4):
    """Exemplar features: a class direction plus noise; ground-truth exemplars overlap 1 with their region."""
    cls = np.repeat(np.arange(1, classes + 1), n_per_class)
    x = rng.normal(scale=noise, size=(cls.size, dim))
    x[np.arange(cls.size), cls - 1] += 3.0
    overlap = np.eye(cls.size)  # region g is exemplar g
    return x, cls, overlap


def test_pruning_keeps_the_ground_truth_class_and_prunes_others():
    rng = np.random.default_rng(0)
    x, cls, overlap = _scene(rng, 40)
    targets = exemplar_class_targets(overlap, cls, 3)
    pruner = ExemplarPruner(PruningConfig(components=4)).fit(x, targets)
    xt, clt, ovt = _scene(np.random.default_rng(1), 10)
    keep = pruner.keep(xt)
    assert keep[np.arange(clt.size), clt - 1].all()          # never the ground-truth exemplar's class
    rep = pruning_report([(keep, ovt, np.ones(clt.size), clt)])
    assert rep.fraction_removed > 0.5                          # the other classes are pruned
    assert rep.coverage_after == pytest.approx(rep.coverage_before) == pytest.approx(1.0)
    # state round-trips through the no-pickle archive (skops for the estimators)
    state, _ = unpack(pack(pruner.state()))
    again = ExemplarPruner(PruningConfig(components=4)).set_state(state)
    np.testing.assert_allclose(again.predict_proba(xt), pruner.predict_proba(xt))


def test_pruning_report_counts_coverage_lost():
    keep = np.array([[True, False], [False, False]])
    overlap = np.array([[0.9, 0.0], [0.0, 0.5]])  # region 0 (class 1) via exemplar 0, region 1 (class 2) via 1
    rep = pruning_report([(keep, overlap, np.array([3, 1]), np.array([1, 2]))])
    assert (rep.labels_before, rep.labels_after, rep.exemplars_removed) == (4, 1, 1)
    assert rep.coverage_before == pytest.approx((3 * 0.9 + 0.5) / 4)
    assert rep.coverage_after == pytest.approx(3 * 0.9 / 4)


def test_constant_detector_for_a_class_without_positives():
    x = np.random.default_rng(0).normal(size=(10, 3))
    targets = np.stack([np.r_[np.ones(5), np.zeros(5)], np.zeros(10)], axis=1).astype(int)
    p = ExemplarPruner(PruningConfig(components=2)).fit(x, targets).predict_proba(x)
    np.testing.assert_array_equal(p[:, 1], 0.0)


def test_pixel_pruning_exemplars_need_purity_and_overlap():
    from nyud.baselines.instance.pruning import pixel_pruning_exemplars

    overlap = np.array([[0.9, 0.5, 0.1], [0.15, 0.1, 0.0]])
    purity = np.array([[0.4, 1.0, 1.0], [1.0, 1.0, 0.0]])
    # region 0: exemplar 0 overlaps most but is impure -> 1; region 1: nothing reaches overlap 0.2
    np.testing.assert_array_equal(pixel_pruning_exemplars(overlap, purity), [1, -1])


def test_pixel_pruning_keeps_ground_truth_pixels_on_their_exemplar():
    from nyud.baselines.instance.pruning import (
        PixelPruner,
        PixelPruningConfig,
        pixel_pruning_training_set,
    )

    rng = np.random.default_rng(0)
    n, m = 40, 3
    region = np.repeat([0, 1], n // 2)                     # pixels 0-19 in region 0 (class 1), rest region 1 (class 2)
    chosen = np.array([0, 1])                              # exemplar 0 for region 0, 1 for region 1
    inside = np.zeros((n, m))
    inside[: n // 2, 0] = inside[n // 2:, 1] = 1.0
    feats = np.stack([inside + rng.normal(scale=0.1, size=(n, m)), rng.normal(size=(n, m))], axis=2)
    x, y, k = pixel_pruning_training_set(feats, region, chosen, np.array([1, 2]))
    assert x.shape == (2 * n, 2) and y.sum() == n
    keep = PixelPruner(2, PixelPruningConfig(threshold=0.2)).fit(x, y, k).keep(feats)
    assert keep.shape == (n, m, 2)
    assert keep[: n // 2, 0, 0].all() and keep[n // 2:, 1, 1].all()   # never the ground-truth label
    assert not keep[: n // 2, 1, 1].any()                               # pixels outside exemplar 1: pruned

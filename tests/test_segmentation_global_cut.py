"""The global tree-cut structured model (baselines/segmentation/global_cut.py): its joint
feature map against eq. 5.7 evaluated directly, its losses against the metrics, loss-augmented
inference against brute force, surrogate labels against the CUB cut."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nyud.baselines.segmentation.global_cut import CutExample, CutTarget, TreeCutModel
from nyud.baselines.segmentation.global_methods import instance_map, surrogate_target
from nyud.metrics.coverage import surrogate_loss
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound

K, DR, DS, DP = 2, 3, 2, 2


def small_world(seed=0):
    rng = np.random.default_rng(seed)
    leaf_map = np.repeat(np.repeat(np.arange(6).reshape(2, 3), 3, axis=0), 3, axis=1)  # 6 x 9
    tree = SegmentationTree(leaf_map, np.array([6, 6, 7, 7, 8, 8, 9, 9, 9, -1]))
    truth = np.zeros(leaf_map.shape, np.int64)
    truth[:, :4], truth[:, 4:7], truth[:3, 7:] = 1, 2, 3
    truth_class = np.array([0, 1, 2, 2])
    edges = np.array([[0, 1], [1, 2], [6, 7], [7, 8], [0, 3], [6, 2]])
    x = CutExample(tree.parent, rng.normal(size=(10, DR)), rng.normal(size=(10, DS)), edges,
                   rng.normal(size=(len(edges), DP)))
    return tree, truth, truth_class, x, rng


def cuts(parent):
    children = {i: [j for j, p in enumerate(parent) if p == i] for i in range(len(parent))}

    def rec(node):
        out = [[node]]
        if children[node]:
            for combo in itertools.product(*(rec(c) for c in children[node])):
                out.append([v for part in combo for v in part])
        return out

    return rec(int(np.flatnonzero(np.asarray(parent) < 0)[0]))


def test_joint_feature_is_eq_5_7_and_losses_are_the_metrics():
    tree, truth, truth_class, x, rng = small_world()
    model = TreeCutModel(K, DR, DS, DP)
    w = rng.normal(size=model.size)
    target, cub = surrogate_target(tree, truth, truth_class, "coverage", default_class=1)
    z_map = instance_map(tree, target.labels)
    for cut in cuts(tree.parent):
        labels = np.zeros(10, np.int64)
        labels[cut] = rng.integers(1, K + 1, len(cut))
        w_reg, w_sem, w_pair = model.unpack(w)
        direct = sum(x.f_reg[i] @ w_reg + x.f_sem[i] @ w_sem[labels[i] - 1] for i in cut)
        direct += sum(x.f_pair[e] @ w_pair for e, (i, j) in enumerate(x.edges) if i in cut and j in cut)
        assert w @ model.joint_feature(x, labels) == pytest.approx(direct)
        assert model.problem(x, w).score(labels) == pytest.approx(direct)
        # eq. 5.22 through the shared overlap block = the metric's surrogate loss on the pixels
        ref = surrogate_loss(instance_map(tree, labels), truth, z_map)
        assert model.loss(target, labels) == pytest.approx(ref, abs=1e-12)
    assert model.loss(target, target.labels) == pytest.approx(0.0, abs=1e-12)


def test_loss_augmented_inference_is_brute_force():
    tree, truth, truth_class, x, rng = small_world(1)
    model = TreeCutModel(K, DR, DS, DP)
    for loss in ("coverage", "hamming"):
        target, _ = surrogate_target(tree, truth, truth_class, loss, default_class=1)
        for _ in range(3):
            w = rng.normal(size=model.size)
            best = -np.inf
            for cut in cuts(tree.parent):
                for cls in itertools.product(range(1, K + 1), repeat=len(cut)):
                    labels = np.zeros(10, np.int64)
                    labels[cut] = cls
                    best = max(best, model.loss(target, labels) + w @ model.joint_feature(x, labels))
            result = model.loss_augmented(x, target, w)
            assert result.status == "optimal"
            got = model.loss(target, result.labels) + w @ model.joint_feature(x, result.labels)
            assert got == pytest.approx(best, abs=1e-9)
            assert result.energy == pytest.approx(best, abs=1e-9)


def test_surrogate_labels_are_the_cub_cut_with_the_most_overlapped_class():
    tree, truth, truth_class, _, _ = small_world()
    target, cub_value = surrogate_target(tree, truth, truth_class, "coverage", default_class=1)
    cub = coverage_upper_bound(tree, truth)
    assert np.flatnonzero(target.labels).tolist() == cub.cut.tolist()
    assert cub_value == cub.weighted
    # node 1 (rows 0-2, cols 3-5) overlaps region 1 on 3 px and region 2 on 6 px: class 2
    for node in cub.cut:
        mask = tree.region_map(int(node))
        ids, counts = np.unique(truth[mask & (truth > 0)], return_counts=True)
        assert target.labels[node] == truth_class[ids[np.argmax(counts)]]
    with pytest.raises(ValueError):
        CutTarget(target.labels, "coverage")

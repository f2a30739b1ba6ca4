"""Stage 2 (§6.1.2): pixel-to-exemplar and transition features by hand, the CRF's joint feature
against its score, the no-edge reduction, and BCFW training on hand-made chains."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.instance.assignment import (
    PAIR_FEATURES,
    UNARY_FEATURES,
    AssignmentInput,
    AssignmentModel,
    assignment_features,
    transition_features,
)
from nyud.baselines.learning.bcfw import BCFWConfig, fit_bcfw

SP = np.array([[0, 0, 1, 1]])
MASKS = np.array([[[1, 1, 0, 0]], [[0, 0, 1, 1]]], dtype=bool)
RGB = np.array([[[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]]], dtype=np.uint8)


def test_assignment_features_by_hand():
    f = assignment_features(SP, MASKS, RGB)
    col = {name: i for i, name in enumerate(UNARY_FEATURES)}
    np.testing.assert_allclose(f[:, :, col["bias"]], 1.0)
    np.testing.assert_allclose(f[:, :, col["inside"]], [[1, 0], [0, 1]])
    diag = np.hypot(1, 4)
    np.testing.assert_allclose(f[:, :, col["distance_2d"]], [[0, 1.5 / diag], [1.5 / diag, 0]])
    np.testing.assert_allclose(f[0, 1, [col["rgb_r"], col["rgb_g"], col["rgb_b"]]], [1, 0, 1])
    np.testing.assert_allclose(f[0, 0, col["rgb_r"]:col["lab_b"] + 1], 0.0, atol=1e-12)


def test_transition_features_by_hand():
    edges, g = transition_features(SP, RGB, np.array([[0.0, 0.2, 0.6, 0.0]]))
    col = {name: i for i, name in enumerate(PAIR_FEATURES)}
    np.testing.assert_array_equal(edges, [[0, 1]])
    assert g[0, col["boundary"]] == pytest.approx(0.4)
    assert g[0, col["lab_difference"]] > 0.5  # red vs blue
    assert np.all(g >= 0)


def _chain(rng, n=8):
    """A chain of superpixels: the first half inside exemplar 0 (class 1), the rest in 1 (class 2)."""
    y = (np.arange(n) >= n // 2).astype(int)
    f = np.zeros((n, 2, len(UNARY_FEATURES)))
    f[..., 0] = 1.0
    f[np.arange(n), y, 1] = 0.8 + 0.2 * rng.random(n)
    f[np.arange(n), 1 - y, 1] = 0.3 * rng.random(n)
    f[..., 2] = rng.random((n, 2)) * 0.2
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    g = np.stack([np.ones(n - 1), rng.random(n - 1), np.zeros(n - 1), np.zeros(n - 1)], axis=1)
    return AssignmentInput(f, np.array([1, 2]), edges, g), y


def test_joint_feature_gives_the_score():
    rng = np.random.default_rng(0)
    x, _ = _chain(rng)
    model = AssignmentModel(num_classes=2)
    w = rng.normal(size=model.size)
    w[-4:] = np.abs(w[-4:])  # Potts weights >= 0: no clipping
    for y in (np.zeros(8, int), np.array([0, 1, 0, 1, 1, 1, 0, 0])):
        assert w @ model.joint_feature(x, y) == pytest.approx(model.score(x, w, y))


def test_without_edges_inference_is_the_unary_argmax():
    rng = np.random.default_rng(1)
    x, _ = _chain(rng)
    x = AssignmentInput(x.features, x.exemplar_classes, np.zeros((0, 2), int), np.zeros((0, 4)))
    model = AssignmentModel(num_classes=2)
    w = rng.normal(size=model.size)
    np.testing.assert_array_equal(model.predict(x, w), model.unary_score(x, w).argmax(axis=1))


def test_bcfw_learns_the_assignment():
    rng = np.random.default_rng(0)
    data = [_chain(rng) for _ in range(3)]
    model = AssignmentModel(num_classes=2)
    res = fit_bcfw(model, [d[0] for d in data], [d[1] for d in data],
                   BCFWConfig(slack_weight=100.0, max_passes=10, gap_tolerance=1e-3))
    x, y = _chain(np.random.default_rng(5))
    np.testing.assert_array_equal(model.predict(x, res.w), y)

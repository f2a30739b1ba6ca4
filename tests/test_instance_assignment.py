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


def _direct_features(sp, masks, rgb, points):
    """Table 6.1's features exemplar by exemplar, pixel loops written out (the obvious way)."""
    from scipy import ndimage
    from skimage.color import rgb2lab

    n, (h, w) = sp.max() + 1, sp.shape
    colour = np.concatenate([rgb / 255.0, rgb2lab(rgb / 255.0) / 100.0], axis=2)
    out = np.zeros((n, len(masks), len(UNARY_FEATURES)))
    for j, mask in enumerate(masks):
        dist = ndimage.distance_transform_edt(~mask) / np.hypot(h, w)
        p = points[mask]
        centre = p.mean(axis=0)
        normal = np.linalg.svd(p - centre)[2][-1]
        for i in range(n):
            site = sp == i
            q = points[site]
            out[i, j] = [1.0, mask[site].mean(), dist[site].mean(),
                         *np.abs(colour[site].mean(axis=0) - colour[mask].mean(axis=0)),
                         np.abs((q - centre) @ normal).mean(), max(q[:, 2].mean() - p[:, 2].max(), 0),
                         max(p[:, 2].min() - q[:, 2].mean(), 0)]
    return out


def test_vectorised_features_match_the_direct_computation():
    rng = np.random.default_rng(3)
    sp = np.repeat(np.repeat(np.arange(12).reshape(3, 4), 4, axis=0), 5, axis=1)   # 12 x 20 image
    rgb = rng.integers(0, 256, size=(12, 20, 3)).astype(np.uint8)
    yy, xx = np.mgrid[:12, :20]
    points = np.stack([xx * 0.1, yy * 0.05 + rng.normal(0, 0.01, (12, 20)), 2 - yy * 0.1 + xx * 0.02], axis=2)
    masks = np.stack([xx < 7, (yy > 5) & (xx > 9), (xx + yy) % 3 == 0])
    want = _direct_features(sp, masks, rgb, points)
    got = assignment_features(sp, masks, rgb, points, chunk=2)
    np.testing.assert_allclose(got, want, atol=1e-9)
    coarse = assignment_features(sp, masks, rgb, points, distance_step=2)
    d = UNARY_FEATURES.index("distance_2d")
    assert np.all(np.abs(coarse[..., d] - want[..., d]) <= 2 * np.sqrt(2) / np.hypot(12, 20) + 1e-12)
    np.testing.assert_allclose(np.delete(coarse, d, axis=2), np.delete(want, d, axis=2), atol=1e-9)
